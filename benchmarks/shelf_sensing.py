"""Why rendered sensing costs the staging shelf: every shelf decision checked against the exact height map.

The catalog orders of ``bench_shelf.py`` (the same orders, the same draws: order ``k`` seeds
``[seed, k]``) are packed by ``pack_order`` with ``K`` slots, told nothing, the planner seeing the
height map of ``--sensing``. At every decision that does not place the arriving item (shelve it,
close the crate) and every time no shelf item goes in after a placement, the same planner is asked
again on the exact height map of the crate as it stands: would the item (or some shelf item) have
fitted? Those are the decisions the sensor got wrong. The planner's second call draws nothing
(``smart`` told nothing is deterministic), so the packing is the one ``bench_shelf.py`` measures.

``--camera noisefree``: the simulated D435 without its noise and edge artefacts (``D435Model().ideal``:
the same viewpoint, occlusion and stereo shadows); ``--fill exact``: the rendered frame, but the
cells no depth point falls in take the exact height instead of their neighbours' (what a perfect
fill of what the camera cannot see would give; a diagnosis, not a station's option).

Per variant it reports the closed crates' mean occupancy, the occupancy when the first item of a
crate found no place and when the crate closed, and the share of each kind of decision that the
exact map contradicts.

    nice -n 10 .venv/bin/python benchmarks/shelf_sensing.py --orders 4 --sensing rendered --json out.json

``--paired-runs A.json B.json`` (two ``bench_shelf.py`` results of the same orders, e.g. the exact
map and rendered frames) prints, per variant, B's closed-crate occupancy minus A's per order (95%
t-interval), and the difference of those costs between the variants: what B's sensing costs each;
with ``--orders N`` (here at least 2), over the first N orders of both runs.
``--across A.json VA B.json VB`` pairs two variants of two runs of the same orders (e.g. a variant run
alone against the stored run's ``0:none``): per order, VB's closed-crate occupancy minus VA's and
its crates minus VA's. ``--summary A.json[,B.json...]`` prints the summary of one run, or of several runs
of consecutive orders (``--first``) taken as one. Wherever a run is named, ``A.json,B.json`` is the
orders of both, in turn.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

import smartpack.sim.orders as orders_mod
from smartpack.cli import run_script
from smartpack.heightmap import HeightMap, frame_grid, heightmap_from_grid
from smartpack.orders import ShelfConfig
from smartpack.planning import get_planner
from smartpack.planning.knowledge import Knowledge
from smartpack.sim.compare import paired_difference
from smartpack.sim.packing import SENSING

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_shelf import cases  # noqa: E402


def exact_fill_heightmap(world, camera, config, wall_band_m: float = 0.010) -> HeightMap:
    """``build_heightmap`` of a rendered frame, the cells with no depth point taking the exact height
    (``heightmap_from_grid`` otherwise: highest point per cell, wall band replicated, median, mean)."""
    r = config.planning.resolution_m
    grid = frame_grid(camera.render(world.shapes()), config, r, wall_band_m)
    exact = np.where(np.isfinite(grid), grid, world.heightmap(r).heights_m)
    return heightmap_from_grid(exact, tuple(config.container.inner_size_m), r, wall_band_m)


class Checker:
    """Wraps ``pack_order``'s sensing and shelf decisions (module docstring)."""

    def __init__(self, fill: str):
        self.fill = fill
        self.world = None
        self.log: list[dict] = []
        self.plan = get_planner("smart")
        self._sense, self._held, self._take = orders_mod.sense, orders_mod.decide_held, orders_mod.decide_take

    @contextmanager
    def installed(self):
        """``pack_order`` senses and decides through this checker inside the block."""
        orders_mod.sense, orders_mod.decide_held = self.sense, self.decide_held
        orders_mod.decide_take = self.decide_take
        try:
            yield self
        finally:
            orders_mod.sense, orders_mod.decide_held, orders_mod.decide_take = self._sense, self._held, self._take

    def sense(self, world, camera, config):
        self.world = world
        if self.fill == "exact" and camera is not None:
            return exact_fill_heightmap(world, camera, config)
        return self._sense(world, camera, config)

    def fits_exact(self, item, planning) -> bool:
        return bool(self.plan(self.world.heightmap(planning.resolution_m), item, planning, rng=None, goods=Knowledge()))

    def decide_held(self, hm, held, shelf, plan, planning, shelf_config, knowledge, rng, rule, **kw):
        d = self._held(hm, held, shelf, plan, planning, shelf_config, knowledge, rng, rule, **kw)
        rec = {"kind": "held", "action": d.action, "occupancy": self.world.occupancy(), "boxes": len(self.world.boxes)}
        if d.action in ("shelve", "new_crate"):
            rec["fits_exact"] = self.fits_exact(held, planning)
        self.log.append(rec)
        return d

    def decide_take(self, hm, shelf, plan, planning, knowledge, order_ending, rng, rule, **kw):
        d = self._take(hm, shelf, plan, planning, knowledge, order_ending, rng, rule, **kw)
        rec = {"kind": "take", "action": None if d is None else d.action, "occupancy": self.world.occupancy(),
               "boxes": len(self.world.boxes), "ending": order_ending}
        if d is None or d.action == "new_crate":
            rec["fits_exact"] = any(self.fits_exact(it, planning) for it in shelf if it is not None)
        self.log.append(rec)
        return d


def crate_phases(log: list[dict]) -> list[tuple[float, float]]:
    """(occupancy at the crate's first item that found no place, occupancy at its close) per closed crate."""
    out, first = [], None
    for x in log:
        if x["kind"] == "held" and x["action"] in ("shelve", "new_crate") and first is None:
            first = x["occupancy"]
        if x["action"] == "new_crate" and x["boxes"] > 0:
            out.append((x["occupancy"] if first is None else first, x["occupancy"]))
            first = None
    return out


def summarise(rows: list[dict], slots: list[int]) -> dict:
    out = {}
    for k in slots:
        rs = [r["variants"][str(k)] for r in rows]
        log = [x for r in rs for x in r["log"]]

        def wrong(kind, action, log=log):
            xs = [x["fits_exact"] for x in log if x["kind"] == kind and x["action"] == action]
            return [int(np.sum(xs)), len(xs)]

        phases = [p for r in rs for p in crate_phases(r["log"])]
        out[str(k)] = {
            "crates": int(sum(r["crates"] for r in rs)),
            "occupancy_closed_mean": float(np.mean([o for r in rs for o in r["crate_occupancy"][:-1]])),
            "shelf_moves_per_item": sum(r["shelf_moves"] for r in rs) / sum(r["items"] for r in rows),
            "shelved_but_fits_exact": wrong("held", "shelve"),
            "closed_but_fits_exact": wrong("held", "new_crate"),
            "no_take_but_one_fits_exact": wrong("take", None),
            "occupancy_first_no_place_mean": float(np.mean([a for a, _ in phases])) if phases else math.nan,
            "occupancy_at_close_mean": float(np.mean([b for _, b in phases])) if phases else math.nan,
        }
    if len(slots) == 2:
        a, b = (str(s) for s in slots)
        both = [r["variants"] for r in rows
                if len(r["variants"][a]["crate_occupancy"]) > 1 and len(r["variants"][b]["crate_occupancy"]) > 1]
        pairs = [(closed_points(v[b]), closed_points(v[a])) for v in both]
        d = paired_difference([x for x, _ in pairs], [y for _, y in pairs])
        out[f"{b}-{a}"] = {"closed_points": [d.mean, d.low, d.high, d.n]}
    return out


def load_orders(spec: str) -> list[dict]:
    """The ``orders`` rows of a result, or of comma-separated results one after the other."""
    return [row for path in spec.split(",") for row in json.loads(Path(path).read_text())["orders"]]


def _same_orders(path_a: str, path_b: str, option: str, orders: int | None = None) -> tuple[list, list]:
    """The ``orders`` rows of two results (``load_orders``), the first ``orders`` of each (None: all);
    ValueError unless they hold the same orders."""
    rows_a, rows_b = load_orders(path_a), load_orders(path_b)
    if orders is not None:
        short = min(len(rows_a), len(rows_b))
        if orders > short:
            raise ValueError(f"--orders {orders}, but a run holds {short}")
        rows_a, rows_b = rows_a[:orders], rows_b[:orders]
    if [r["order"] for r in rows_a] != [r["order"] for r in rows_b]:
        raise ValueError(f"{option}: the two runs hold different orders")
    return rows_a, rows_b


def closed_points(variant: dict) -> float:
    """Mean occupancy of an order's closed crates (every crate but its last), points; NaN with one crate."""
    occ = variant["crate_occupancy"]
    return 100 * float(np.mean(occ[:-1])) if len(occ) > 1 else math.nan


def paired_runs(path_a: str, path_b: str, variants=("0:none", "3:none"), orders: int | None = None) -> dict:
    """Per variant, B minus A in closed-crate occupancy per order, points (module docstring); the first
    ``orders`` of both runs (None: all)."""
    rows_a, rows_b = _same_orders(path_a, path_b, "--paired-runs", orders)
    cost = {v: [closed_points(b["variants"][v]) - closed_points(a["variants"][v]) for a, b in zip(rows_a, rows_b)]
            for v in variants}
    out = {}
    for v in variants:
        d = paired_difference(cost[v], [0.0] * len(cost[v]))
        out[v] = [d.mean, d.low, d.high, d.n]
    if len(variants) == 2:
        d = paired_difference(cost[variants[1]], cost[variants[0]])
        out[f"{variants[1]} - {variants[0]}"] = [d.mean, d.low, d.high, d.n]
    half = len(rows_a) // 2
    out["halves"] = {v: [float(np.nanmean(cost[v][:half])), float(np.nanmean(cost[v][half:]))] for v in variants}
    out["spread"] = {}
    for name, rows in (("A", rows_a), ("B", rows_b)):
        for v in variants:
            occ = [100 * o for r in rows for o in r["variants"][v]["crate_occupancy"][:-1]]
            out["spread"][f"{name} {v}"] = [len(occ), float(np.std(occ)), int(sum(o < 30 for o in occ))]
    return out


def across_runs(path_a: str, variant_a: str, path_b: str, variant_b: str, orders: int | None = None) -> dict:
    """Per order, ``variant_b`` of run B minus ``variant_a`` of run A: closed-crate occupancy in points and
    crates, each as [mean, low, high, orders] (95% t-interval); orders with a closed crate in both, of the
    first ``orders`` of both runs (None: all)."""
    rows_a, rows_b = _same_orders(path_a, path_b, "--across", orders)
    va = [r["variants"][variant_a] for r in rows_a]
    vb = [r["variants"][variant_b] for r in rows_b]
    closed = [(closed_points(b), closed_points(a)) for a, b in zip(va, vb)]
    closed = [(x, y) for x, y in closed if not (math.isnan(x) or math.isnan(y))]
    d = paired_difference([x for x, _ in closed], [y for _, y in closed])
    c = paired_difference([b["crates"] for b in vb], [a["crates"] for a in va])
    return {"closed_points": [d.mean, d.low, d.high, d.n], "crates": [c.mean, c.low, c.high, c.n]}


def report_runs(args) -> None:
    """Print what ``--across``, ``--summary`` or ``--paired-runs`` reads from stored runs."""
    if args.across:
        for k, (mean, low, high, n) in across_runs(*args.across, orders=args.orders).items():
            print(f"{args.across[3]} - {args.across[1]}, {k.replace('_', ' ')}: {mean:+.2f} [{low:+.2f}, {high:+.2f}] "
                  f"({n} orders)")
    elif args.summary:
        rows = load_orders(args.summary)[:args.orders]
        print(json.dumps(summarise(rows, sorted(int(k) for k in rows[0]["variants"])), indent=1))
    else:
        out = paired_runs(*args.paired_runs, orders=args.orders)
        for k, v in out.pop("halves").items():
            print(f"{k}: first half of the orders {v[0]:+.1f}, second half {v[1]:+.1f} points")
        for k, (n, sd, low) in out.pop("spread").items():
            print(f"{k}: {n} closed crates, standard deviation {sd:.1f} points, {low} below 30% full")
        for k, (mean, low, high, n) in out.items():
            print(f"{k}: {mean:+.1f} [{low:+.1f}, {high:+.1f}] points ({n} orders)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paired-runs", nargs=2, metavar=("A.json", "B.json"), default=None)
    parser.add_argument("--across", nargs=4, metavar=("A.json", "VA", "B.json", "VB"), default=None)
    parser.add_argument("--summary", metavar="A.json[,B.json...]", default=None)
    parser.add_argument("--orders", type=int, default=None,
                        help="orders to pack (default 4); with --paired-runs, --across or --summary, the first N")
    parser.add_argument("--first", type=int, default=0, help="skip this many of the workload's orders")
    parser.add_argument("--slots", default="0,3", help="comma-separated slot counts, told nothing")
    parser.add_argument("--sensing", choices=SENSING, default="rendered")
    parser.add_argument("--camera", choices=("d435", "noisefree"), default="d435")
    parser.add_argument("--fill", choices=("neighbours", "exact"), default="neighbours")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    reading = next((opt for opt, given in (("--across", args.across), ("--summary", args.summary),
                                           ("--paired-runs", args.paired_runs)) if given), None)
    least = 2 if reading else 1  # a paired interval needs two orders
    if args.orders is not None and args.orders < least:
        print(f"shelf_sensing: --orders: expected at least {least}, got {args.orders}", file=sys.stderr)
        return 2
    try:
        slots = [int(s) for s in args.slots.split(",")]
    except ValueError:
        print(f"shelf_sensing: --slots: expected comma-separated slot counts, got {args.slots!r}", file=sys.stderr)
        return 2
    if reading:
        try:
            report_runs(args)
        except (OSError, ValueError, KeyError, IndexError) as exc:  # json's decode error is a ValueError
            print(f"shelf_sensing: {reading}: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 2
        return 0
    cv2.setNumThreads(1)
    from smartpack.sim.d435 import D435Model

    model = D435Model().ideal if args.camera == "noisefree" else None
    checker = Checker(args.fill)
    t0 = time.time()
    rows = []
    for k, case in list(enumerate(cases("catalog", args.first + (args.orders or 4), args.seed)))[args.first:]:
        row = {"order": case["order"].name, "items": len(case["order"].items), "variants": {}}
        for s in slots:
            checker.log = []
            with checker.installed():
                res = orders_mod.pack_order(case["order"], case["config"], "smart", shelf=ShelfConfig(s),
                                            operator=case["operator"], sensing=args.sensing,
                                            rng=np.random.default_rng([args.seed, k]), knowledge=Knowledge(),
                                            camera_model=model)
            row["variants"][str(s)] = {"crates": res.crates, "crate_occupancy": list(res.crate_occupancy),
                                       "shelf_moves": res.shelf_moves, "items_placed": res.items_placed,
                                       "log": checker.log}
            print(f"shelf_sensing: {row['order']} {s} slots: {res.crates} crates "
                  f"({', '.join(f'{100 * o:.1f}%' for o in res.crate_occupancy)})", file=sys.stderr, flush=True)
        rows.append(row)
    summary = summarise(rows, slots)
    out = {"command": " ".join(sys.argv), "sensing": args.sensing, "camera": args.camera, "fill": args.fill,
           "wall_s": time.time() - t0, "summary": summary, "orders": rows}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
