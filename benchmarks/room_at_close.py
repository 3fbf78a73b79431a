"""Where the room goes when a container closes: per workload and planner, paired, exact height map.

For each container of a set (``bench_generalise.py``'s workloads and containers: the same items
and error draws), every planner packs it and, at the close, the crate's volume is split into the
goods placed (occupancy), the empty volume trapped under placed goods, and the open volume above
the top surface; ``bare floor`` is the share of the floor no good covers. With ``--verbose`` the
good that closed each container is listed.

``--params k=v,...`` adds ``smart+params``: ``smart`` with those ``SmartParams`` fields changed
(weights tried on the tuning set), told what ``--knowledge`` says, beside the planners listed;
given more than once, ``smart+params1``, ``smart+params2``, ... in turn.

``--container L,W,H`` (mm) packs every workload's goods into that container instead of the one the
set names (the goods stay as generated: e.g. the tuning set's crate goods in an 800 x 700 x 2000 mm
roll container, a tall target to tune on without tuning on BED-BPP's orders).

    nice -n 10 .venv/bin/python benchmarks/room_at_close.py --set tuning --planners smart:none,hm \
        --containers 10
    nice -n 10 .venv/bin/python benchmarks/room_at_close.py --set tuning --container 800,700,2000 \
        --planners smart:none --containers 2 --params w_top=0
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from smartpack.cli import run_script
from smartpack.planning.smart import SmartParams
from smartpack.sim.assortments import SETS, workload_set
from smartpack.sim.compare import paired_difference
from smartpack.sim.packing import NOTHING, pack_container, station_for
from smartpack.sim.sweep import KNOWLEDGE, PlannerSpec, Task
from smartpack.sim.world import SimulatedOperator, World
from smartpack.station import StationConfig

CELL_M = 0.002  # the exact height map's cells for the split of the volume


def room(result, size_m) -> tuple[float, float, float]:
    """(trapped under goods, open above the surface, bare floor) as shares of the crate's volume / floor."""
    world = World(size_m)
    for b in result.boxes:
        world.add(b)
    h = world.heightmap(CELL_M).heights_m
    L, W, H = size_m
    below_surface = float(h.sum()) * CELL_M ** 2
    placed = sum(b.sx_m * b.sy_m * b.sz_m for b in result.boxes)
    return (below_surface - placed) / (L * W * H), 1.0 - below_surface / (L * W * H), float((h < 0.005).mean())


def _diff(occ, base) -> str:
    """The paired difference of two planners' occupancies in points with its 95% interval ("" when alike)."""
    d = paired_difference(occ, base)
    return "" if np.isnan(d.low) else f"{100 * d.mean:+.1f} [{100 * d.low:+.1f}, {100 * d.high:+.1f}]"


def parse_container(text: str) -> tuple[float, float, float]:
    """``L,W,H`` in mm as metres; raises ValueError on anything else."""
    try:
        size_mm = [float(v) for v in text.split(",")]
    except ValueError:
        size_mm = []
    if len(size_mm) != 3 or not all(v > 0 for v in size_mm):
        raise ValueError(f"--container: expected L,W,H in mm, three positive numbers, got {text!r}")
    return tuple(v / 1e3 for v in size_mm)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=SETS, default="tuning")
    parser.add_argument("--workloads", default=None, help="comma-separated names: only these of the set")
    parser.add_argument("--planners", default="smart:none,hm", help="the first is the baseline of the differences")
    parser.add_argument("--knowledge", choices=KNOWLEDGE, default="none")
    parser.add_argument("--containers", type=int, default=10)
    parser.add_argument("--first", type=int, default=0, help="the first container's index (default 0)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--params", action="append", default=[],
                        help="k=v,...: add smart+params, smart with these SmartParams (repeatable)")
    parser.add_argument("--container", default=None, help="L,W,H in mm: pack every workload into this container")
    parser.add_argument("--verbose", action="store_true", help="list the good that closed each container")
    args = parser.parse_args(argv)

    def fail(msg: str) -> int:
        print(f"room_at_close: {msg}", file=sys.stderr)
        return 2

    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    try:
        specs = {p: PlannerSpec.parse(p) for p in planners}
        names = ["smart+params"] if len(args.params) == 1 else [f"smart+params{i + 1}" for i in range(len(args.params))]
        for name, text in zip(names, args.params):
            changes = [c for c in (c.strip() for c in text.split(",")) if c]
            if not changes:
                raise ValueError(f"--params: expected k=v,..., got {text!r}")
            try:
                SmartParams.changed(changes)
            except ValueError as exc:
                raise ValueError(f"--params: {exc}") from None
            specs[name] = PlannerSpec(name, "smart", params=tuple(changes))
            planners.append(name)
        workloads = workload_set(args.set)
        if args.container is not None:
            size_m = parse_container(args.container)
            workloads = [dataclasses.replace(w, container_size_m=size_m) for w in workloads]
    except ValueError as exc:
        return fail(str(exc))
    if args.containers < 1:
        return fail(f"--containers: expected at least 1, got {args.containers}")
    if args.first < 0:
        return fail(f"--first: expected at least 0, got {args.first}")
    if args.workloads:
        wanted = {w.strip() for w in args.workloads.split(",") if w.strip()}
        workloads = [w for w in workloads if w.name in wanted]
        if not workloads:
            return fail(f"--workloads: none of {sorted(wanted)} in set {args.set}")
    t0 = time.process_time()
    pooled: dict[str, list[float]] = {p: [] for p in planners}  # every container of every workload, in turn
    print("| workload | planner | occupancy | - first (points) [95% CI] | trapped under | open above | bare floor |")
    print("|---|---|---|---|---|---|---|")
    for w in workloads:
        config = station_for(StationConfig(), w.container_size_m, margin_m=w.margin_m)
        operator = SimulatedOperator(w.error_m, w.error_rad)
        told = {"none": NOTHING, "assortment": w.knowledge(), "order": "order"}
        occ: dict[str, list[float]] = {p: [] for p in planners}
        split: dict[str, list[tuple]] = {p: [] for p in planners}
        closed: dict[str, list[str]] = {p: [] for p in planners}
        for c in range(args.first, args.first + args.containers):
            task = Task(w, c, ("smart",), args.knowledge, "ideal", args.seed)  # the sweep's seeds
            items = w.container_items(np.random.default_rng([*task.entropy(), 0]))
            for p in planners:
                spec = specs[p]
                r = pack_container(items, spec.config(config), spec.plan(), operator=operator, sensing="ideal",
                                   rng=np.random.default_rng([*task.entropy(), 1]),
                                   knowledge=told[spec.knowledge(args.knowledge)])
                occ[p].append(r.occupancy)
                split[p].append(room(r, w.container_size_m))
                closed[p].append(f"{100 * r.occupancy:.1f}%: {r.closed_reason}")
        for p in planners:
            pooled[p] += occ[p]
            diff = _diff(occ[p], occ[planners[0]]) if p != planners[0] else ""
            a = 100 * np.mean(split[p], axis=0)
            print(f"| {w.name} | {p} | {100 * np.mean(occ[p]):.1f}% | {diff} | {a[0]:.1f}% | {a[1]:.1f}% | "
                  f"{a[2]:.1f}% |", flush=True)
            if args.verbose:
                for line in closed[p]:
                    print(f"    {p}: {line}", file=sys.stderr)
    if len(workloads) > 1:
        for p in planners:
            diff = _diff(pooled[p], pooled[planners[0]]) if p != planners[0] else ""
            print(f"| all {len(workloads)} | {p} | {100 * np.mean(pooled[p]):.1f}% | {diff} | | | |")
    for name, text in zip(names, args.params):
        print(f"\n{name}: {text}")
    where = "" if args.container is None else f", in a {args.container} mm container"
    first = "" if args.first == 0 else f" from container {args.first}"
    print(f"\n{args.set} set{where}, {args.containers} containers{first}, seed {args.seed}, told {args.knowledge}; "
          f"{time.process_time() - t0:.0f} s CPU")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
