"""What knowing the whole arrival sequence gives on cut sequences (an analysis, not the benchmark).

The cut workload (``smartpack.sim.assortments.cut_items``) is the crate guillotine-cut into 10-30
pieces, shuffled: a packing of 100% exists, but the pieces come in random order and the crate
closes at the first one that fits nowhere. How much of it can any planner that places one piece at
a time, in arrival order, reach? This script searches with the whole sequence known, in order
(more than any station is told: told the order, it knows the pieces, not their order):

- a beam of ``--beam`` states; each piece in turn goes to each state's ``--branch`` best positions
  of the lookahead's base planner (``lookahead._BasePlanner.positions``: ``smart``'s terms, windows
  blocked on an x side and a y side, every footprint quadrant supported, on the 10 mm grid of the
  pieces' sides, margin 0);
- a child is valued by its volume plus what the base planner packs of the rest of the sequence
  after it (a rollout, itself a complete packing); the ``--beam`` best children go on;
- the result is the fullest packing met: a state where the next piece fits nowhere, or a rollout.

Every reported packing is replayed into ``smartpack.sim.world.World`` as boxes: its occupancy is the
world's, and the replay counts the boxes that would tip by ``World.is_stable`` (the check of
``pack_container``). ``--beam 1 --branch 1`` is the base planner alone. The containers are those of
``bench_generalise.py --set fixed --workloads cut --seed S`` (the same pieces in the same order), so
its stored runs pair per container (``--paired``).

``--rollouts R`` also packs each container told the order: each piece at the best of its
``--branch`` positions by the mean volume the base planner packs after it in ``R`` shuffles of the
pieces still to come (the lookahead of ``smart:order``, with no guard and as many positions and
rollouts as asked).

``--shelf-slots K,K`` also packs each container's pieces as one order at a station with a staging
shelf of K slots (``smartpack.sim.orders.pack_order``, ``smart`` told nothing and told the order,
the exact map): a piece that fits nowhere waits on the shelf instead of closing the crate, and the
crate's occupancy as it goes out is reported (the pieces left over go into further crates).

    .venv/bin/python benchmarks/cut_bound.py --containers 12 --beam 16 --branch 6
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from smartpack.cli import OneLineParser, run_script
from smartpack.domain import Item
from smartpack.orders import Order, ShelfConfig
from smartpack.planning.lookahead import CoarseMap, LookaheadParams, _BasePlanner
from smartpack.planning.smart import SmartParams
from smartpack.sim.assortments import fixed_workloads
from smartpack.sim.compare import paired_difference
from smartpack.sim.orders import pack_order
from smartpack.sim.packing import NOTHING, station_for
from smartpack.sim.sweep import Task
from smartpack.sim.world import PlacedBox, World
from smartpack.station import StationConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sibling benchmark scripts
from bench_plan import cpu_model  # noqa: E402

CELL_M = 0.010  # the cut's grid: every piece's side and the crate's are multiples of it
DISTINCT_M = 0.02  # a position this close to a kept one of the same footprint is not another branch


@dataclass(frozen=True)
class Put:
    """One piece's position: footprint ``sx x sy`` centred at (x, y), top at ``top_m``; metres, crate frame."""

    x_m: float
    y_m: float
    sx_m: float
    sy_m: float
    top_m: float
    d_m: float
    """The piece's height, metres: it rests at ``top_m - d_m``."""


def distinct(found: list, n: int) -> list:
    """Up to ``n`` of ``found`` (best first), skipping any within ``DISTINCT_M`` of a kept one of the same footprint.

    ``lookahead.distinct_candidates`` for the base planner's positions, which carry footprints, not yaws."""
    kept: list = []
    for f in found:
        if len(kept) >= n:
            break
        if all(f[3:5] != k[3:5] or math.hypot(f[1] - k[1], f[2] - k[2]) >= DISTINCT_M for k in kept):
            kept.append(f)
    return kept


def rollout(base: _BasePlanner, heights: np.ndarray, rest: list[Item]) -> list[Put]:
    """The base planner's positions for ``rest`` in order on a copy of ``heights``, until one fits nowhere."""
    h = heights.copy()
    out = []
    for item in rest:
        best = base.positions(h, item, 1)
        if not best:
            break
        _, x, y, sx, sy, top = best[0]
        base.cm.cover(h, x, y, sx, sy, top)
        out.append(Put(x, y, sx, sy, top, item.d_m))
    return out


def volume_m3(puts: list[Put]) -> float:
    """The pieces' volume, m^3."""
    return sum(p.sx_m * p.sy_m * p.d_m for p in puts)


def base_planner(size_m) -> _BasePlanner:
    """The lookahead's base planner on the empty crate of ``size_m`` at ``CELL_M``, margin 0 (the cut's)."""
    config = StationConfig().planning
    cm = CoarseMap(World(tuple(size_m)).heightmap(config.resolution_m), CELL_M)
    return _BasePlanner(cm, 0.0, config.yaws, LookaheadParams(), SmartParams())


def search(items: list[Item], base: _BasePlanner, beam: int, branch: int) -> tuple[list[Put], int]:
    """(the fullest packing found, states expanded) for ``items`` in arrival order, from ``base``'s empty crate."""
    cm = base.cm
    best = rollout(base, cm.heights, items)
    best_m3 = volume_m3(best)
    states: list[tuple[np.ndarray, list[Put]]] = [(cm.heights, [])]
    expanded = 0
    for t, item in enumerate(items):
        children = []
        for heights, puts in states:
            expanded += 1
            for _, x, y, sx, sy, top in distinct(base.positions(heights, item, 4 * branch), branch):
                h = heights.copy()
                cm.cover(h, x, y, sx, sy, top)
                path = [*puts, Put(x, y, sx, sy, top, item.d_m)]
                full = path + rollout(base, h, items[t + 1 :])
                full_m3 = volume_m3(full)
                if full_m3 > best_m3:
                    best, best_m3 = full, full_m3
                children.append((full_m3, len(children), h, path))
        if not children:  # the piece fits in no state: every state ended here
            break
        children.sort(key=lambda c: (-c[0], c[1]))  # ties: the earlier state's, the better position first
        states = [(h, path) for _, _, h, path in children[:beam]]
    return best, expanded


def told_the_order(items: list[Item], base: _BasePlanner, branch: int, rollouts: int,
                   rng: np.random.Generator) -> list[Put]:
    """Each piece in arrival order at the best of its ``branch`` positions by the mean volume the base planner
    packs after it in ``rollouts`` shuffles of the pieces still to come (the same shuffles for each position),
    until a piece fits nowhere: the lookahead told the order, with no guard and as many positions and rollouts
    as asked."""
    h = base.cm.heights.copy()
    out: list[Put] = []
    for t, item in enumerate(items):
        found = distinct(base.positions(h, item, 4 * branch), branch)
        if not found:
            break
        rest = items[t + 1 :]
        futures = [[rest[k] for k in rng.permutation(len(rest))] for _ in range(rollouts)] if rest else []
        values = []
        for _, x, y, sx, sy, top in found:
            child = h.copy()
            base.cm.cover(child, x, y, sx, sy, top)
            values.append(np.mean([base.rollout(child, f) for f in futures]) if futures else 0.0)
        _, x, y, sx, sy, top = found[int(np.argmax(values))]  # the first on a tie: the base planner's choice
        base.cm.cover(h, x, y, sx, sy, top)
        out.append(Put(x, y, sx, sy, top, item.d_m))
    return out


def with_shelf(items: list[Item], size_m, slots: int, slot_m: tuple[float, float], told: str,
               rng: np.random.Generator) -> dict:
    """The pieces as one order at a station with a staging shelf of ``slots`` (``pack_order``, ``smart``,
    the exact map, margin 0): {"occupancy" (the first crate's, as it went out), "crates", "items_placed"
    (over all its crates), "shelf_moves", "unstable"}. ``told``: "none" or "order"."""
    config = station_for(StationConfig(), size_m, margin_m=0.0)
    r = pack_order(Order("cut", tuple(items)), config, "smart", shelf=ShelfConfig(slots, slot_m), sensing="ideal",
                   rng=rng, knowledge="order" if told == "order" else NOTHING)
    return {"occupancy": r.crate_occupancy[0], "crates": r.crates, "items_placed": r.items_placed,
            "shelf_moves": r.shelf_moves, "unstable": r.unstable}


def replay(puts: list[Put], size_m) -> tuple[float, int]:
    """(occupancy, boxes that would tip) of ``puts`` put as boxes, in order, into an empty ``World`` of ``size_m``.

    Raises AssertionError for a box outside the crate or not resting where the coarse map put it: a
    packing the search must never report."""
    L, W, H = size_m
    world = World(tuple(size_m))
    unstable = 0
    for p in puts:
        inside_x = p.sx_m / 2 - 1e-6 <= p.x_m <= L - p.sx_m / 2 + 1e-6
        if not (inside_x and p.sy_m / 2 - 1e-6 <= p.y_m <= W - p.sy_m / 2 + 1e-6):
            raise AssertionError(f"a piece at ({p.x_m:.3f}, {p.y_m:.3f}) m reaches through a wall")
        box = PlacedBox(p.sx_m, p.sy_m, p.d_m, p.x_m, p.y_m, 0.0)
        box = PlacedBox(p.sx_m, p.sy_m, p.d_m, p.x_m, p.y_m, world.rest_height(box))  # dropped onto what is there
        if abs(box.z_top_m - p.top_m) > 1e-6 or box.z_top_m > H + 1e-6:
            raise AssertionError(f"the coarse map put a top at {p.top_m:.3f} m, the world at {box.z_top_m:.3f} m"
                                 f" (H_max {H:.3f} m)")
        unstable += not world.is_stable(box)
        world.add(box)
    return world.occupancy(), unstable


def stored_occupancy(path: Path, planner: str) -> dict[int, float]:
    """Per cut container, ``planner``'s occupancy in a stored ``bench_generalise.py`` run."""
    d = json.loads(path.read_text())
    try:
        out = {r["container"]: r["planners"][planner]["occupancy"] for r in d["containers_raw"]
               if r["workload"] == "cut" and planner in r["planners"]}
    except (KeyError, TypeError, AttributeError):
        raise ValueError(f"{path}: not a bench_generalise.py run (no containers_raw of planners)") from None
    if not out:
        raise ValueError(f"{path}: no cut container packed by {planner!r}")
    return out


def main(argv=None) -> int:
    ap = OneLineParser(prog="cut_bound.py", description=__doc__.split("\n")[0])
    ap.add_argument("--containers", type=int, default=12)
    ap.add_argument("--first", type=int, default=0, help="index of the first container")
    ap.add_argument("--seed", type=int, default=0, help="bench_generalise.py's --seed")
    ap.add_argument("--beam", type=int, default=16)
    ap.add_argument("--branch", type=int, default=6, help="positions tried per state and piece")
    ap.add_argument("--rollouts", type=int, default=0,
                    help="also the lookahead told the order: this many shuffles per position, --branch positions")
    ap.add_argument("--shelf-slots", default="", help="comma-separated slot counts: also the pieces as one order at a"
                    " station with a staging shelf, told nothing and told the order (the first crate's occupancy)")
    ap.add_argument("--slot-mm", default="400,300", help="a shelf slot's footprint, mm (default the station's)")
    ap.add_argument("--paired", type=Path, help="a stored bench_generalise.py run to pair with, per container")
    ap.add_argument("--planners", default="smart:none,smart:order", help="the stored run's planners to pair with")
    ap.add_argument("--baseline", help="the stored planner every difference is paired with (default the first)")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--table", nargs="+", type=Path, help="runs of this script (--json): their table, with --paired")
    a = ap.parse_args(argv)
    if a.containers < 1 or a.first < 0 or a.beam < 1 or a.branch < 1 or a.rollouts < 0 or a.seed < 0:
        ap.error("--containers, --beam and --branch must be at least 1, --first, --rollouts and --seed at least 0")
    try:
        slot_counts = [int(k) for k in a.shelf_slots.split(",")] if a.shelf_slots else []
        slot_m = tuple(float(v) / 1e3 for v in a.slot_mm.split(","))
        shelves = [ShelfConfig(k, slot_m) for k in slot_counts]
        ShelfConfig(0, slot_m)  # the footprint checked with no slot count given too
    except ValueError as e:
        ap.error(f"--shelf-slots / --slot-mm: {e}")
    if a.json and (a.json.is_dir() or not a.json.parent.is_dir() or not os.access(a.json.parent, os.W_OK)):
        ap.error(f"--json: cannot write {a.json}")  # said before the search, not after it
    stored = {}
    if a.paired:
        try:
            planners = a.planners.split(",")
            if a.baseline:  # the baseline first: print_table pairs with the first
                planners = [a.baseline, *(p for p in planners if p != a.baseline)]
            stored = {p: stored_occupancy(a.paired, p) for p in planners}
        except (OSError, ValueError) as e:
            ap.error(f"--paired: {e}")
    elif a.baseline:
        ap.error("--baseline: a stored planner, with --paired")
    if a.table:
        try:
            runs = [json.loads(f.read_text()) for f in a.table]
            containers = sorted(packings(runs[0])[0][1])
            for run in runs[1:]:
                packings(run)
        except OSError as e:
            ap.error(f"--table: {e}")
        except (ValueError, KeyError, TypeError, IndexError, AttributeError) as e:
            ap.error(f"--table: not runs of cut_bound.py --json ({type(e).__name__}: {e})")
    else:
        containers = list(range(a.first, a.first + a.containers))
    for p, s in stored.items():
        if missing := [c for c in containers if c not in s]:
            ap.error(f"--paired: {p} did not pack cut container {', '.join(map(str, missing))}")
    if a.table:
        print_table(runs, stored)
        return 0
    cut = next(w for w in fixed_workloads() if w.name == "cut")
    rows = []
    t0 = time.perf_counter()
    for c in containers:
        task = Task(cut, c, (), seed=a.seed)
        items = cut.container_items(np.random.default_rng([*task.entropy(), 0]))
        t = time.perf_counter()
        base = base_planner(cut.container_size_m)
        puts, expanded = search(items, base, a.beam, a.branch)
        occ, unstable = replay(puts, cut.container_size_m)
        greedy, _ = replay(rollout(base, base.cm.heights, items), cut.container_size_m)
        row = {"container": c, "pieces": len(items), "placed": len(puts), "occupancy": occ, "unstable": unstable,
               "base_occupancy": greedy, "expanded": expanded, "search_s": time.perf_counter() - t}
        if a.rollouts:
            told, row["told_unstable"] = replay(
                told_the_order(items, base, a.branch, a.rollouts, np.random.default_rng([*task.entropy(), 2])),
                cut.container_size_m)
            row["told_order"] = told
        for shelf in shelves:
            for told_what in ("none", "order"):
                row[f"shelf{shelf.slots}:{told_what}"] = with_shelf(
                    items, cut.container_size_m, shelf.slots, shelf.slot_m, told_what,
                    np.random.default_rng([*task.entropy(), 1]))
        row.update({p: s[c] for p, s in stored.items() if c in s})
        rows.append(row)
        print(f"container {c}: {len(items)} pieces, searched {100 * occ:.1f}% ({len(puts)} placed, {unstable} would"
              f" tip), base planner {100 * greedy:.1f}%, search {row['search_s']:.1f} s", file=sys.stderr)
    run = {"argv": sys.argv[1:] if argv is None else argv,
           "machine": {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version()},
           "finished_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()), "paired": str(a.paired or ""),
           "seed": a.seed, "beam": a.beam, "branch": a.branch, "rollouts": a.rollouts, "slot_mm": a.slot_mm,
           "wall_s": time.perf_counter() - t0, "containers": rows}
    if a.json:  # before the table: a run is never lost to its printing
        try:
            a.json.write_text(json.dumps(run, indent=1))
        except OSError as e:
            print(f"cut_bound.py: cannot write {a.json}: {e.strerror}", file=sys.stderr)
            return 1
    print(f"cut sequences, seed {a.seed}, containers {containers[0]}-{containers[-1]}, {run['wall_s']:.0f} s")
    print_table([run], stored)
    return 0


def packings(run: dict) -> list[tuple[str, dict[int, float]]]:
    """(label, occupancy per container) of each packing in a run of this script."""
    rows = run["containers"]
    out = []
    if run["beam"] > 1 or run["branch"] > 1:
        out.append((f"searched, the sequence known: beam {run['beam']} x {run['branch']} positions", "occupancy"))
    out.append(("base planner alone (10 mm)", "base_occupancy"))
    if run["rollouts"]:
        out.append((f"told the order: {run['branch']} positions x {run['rollouts']} rollouts, no guard", "told_order"))
    shelved = {k for r in rows for k in r if k.startswith("shelf")}  # "shelfK:told"
    for key in sorted(shelved, key=lambda k: (int(k[5:].split(":")[0]), k)):
        slots, told = key[5:].split(":")
        told = "nothing" if told == "none" else "the order"
        slot = run.get("slot_mm", "400,300").replace(",", " x ")
        out.append((f"{slots} shelf slot{'' if slots == '1' else 's'} of {slot} mm, told {told}" if slots != "0" else
                    f"no shelf (`pack_order`), told {told}", key))
    return [(label, {r["container"]: r[key]["occupancy"] if isinstance(r[key], dict) else r[key] for r in rows})
            for label, key in out]


def print_table(runs: list[dict], stored: dict[str, dict[int, float]]) -> None:
    """Every packing of ``runs`` and the ``stored`` planners, over the containers of the first run, each paired
    with the first stored planner (or, with none stored, the base planner alone)."""
    rows = []
    for p in [p for run in runs for p in packings(run)] + [(f"stored `{p}`", s) for p, s in stored.items()]:
        if p not in rows:  # the base planner alone is in every run
            rows.append(p)
    containers = sorted(rows[0][1])
    if stored:
        base_label, base = next(iter(stored.items()))
        base_label = f"`{base_label}`"
    else:
        base_label, base = next((label, v) for label, v in rows if label.startswith("base planner alone"))
    print(f"| packing | containers | occupancy | - {base_label}, points [95% CI] |\n|---|---|---|---|")
    for label, values in rows:
        if any(c not in values for c in containers):
            print(f"| {label} | not every container of the first run | | |")
            continue
        v = np.array([values[c] for c in containers])
        b = np.array([base[c] for c in containers])
        print(f"| {label} | {len(v)} | {100 * v.mean():.1f}% | {_interval(v, b)} |")


def _interval(a: np.ndarray, b: np.ndarray) -> str:
    d = paired_difference(a, b)
    if math.isnan(d.low):  # one container: no interval
        return f"{100 * d.mean:+.1f}"
    return f"{100 * d.mean:+.1f} [{100 * d.low:+.1f}, {100 * d.high:+.1f}]"


if __name__ == "__main__":
    sys.exit(run_script(main))
