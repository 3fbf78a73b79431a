"""A height map that remembers: would keeping what earlier frames saw help the planners on rendered frames?

The station builds each height map from one frame: the cells no depth point reaches (beside tall
goods, in the stereo shadows) take their neighbours' heights (``heightmap.fill_grid``), and read
high beside every tall good. Nothing in the crate moves between two frames but the goods placed in
between, so those cells could keep what an earlier frame saw there instead. This analysis packs with
such a map (``memory_grid``): each cell the highest point of the newest frame that saw it; a cell
the new frame misses keeps its last seen height, raised to the top of every box placed since whose
footprint, grown by the margin, covers the cell; a cell never seen is filled from its neighbours as
before. ``--poses placed`` (the default) takes the boxes as the simulated operator put them, which a
station cannot know (the map's best case); ``--poses planned`` takes them as planned, as a station
would know them (within the operator's error), and is for ``generalise`` only (one plan per item).
Not a station option.

``generalise`` packs ``bench_generalise.py``'s containers and ``shelf`` ``bench_shelf.py``'s orders
with the memory map; the arguments after the mode (but ``--poses``) are theirs, with ``--sensing
rendered``. The sensing is replaced in this process, so they run in one process (``--jobs 1``, no
Ray); their JSON, marked ``"map": "memory"``, pairs with a stored run of the same containers
(``paired_runs.py``, ``shelf_sensing.py --paired-runs``).

``closes`` packs the tuning set with ``smart`` told nothing on rendered frames (the station's own
map) and, at every crate it closes, asks the planner again on the exact map of the crate: would the
item have fitted? Where it would, it counts the cells under that exact placement that the rendered
map reads more than 5 mm above its rest height, and of them those no depth point reached.

    nice -n 5 .venv/bin/python benchmarks/map_memory.py generalise --set tuning --planners smart:none,dbl \
        --containers 8 --sensing rendered --json memory.json
    .venv/bin/python benchmarks/paired_runs.py benchmarks/results/generalise_tuning8_rendered_base_2026-12-24.json \
        memory.json --planner smart:none
    nice -n 5 .venv/bin/python benchmarks/map_memory.py closes --containers 6
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np

import smartpack.sim.orders as orders_mod
import smartpack.sim.packing as packing_mod
from smartpack.cli import run_script
from smartpack.heightmap import HeightMap, frame_grid, heightmap_from_grid
from smartpack.planning import PLANNERS
from smartpack.planning.cost import footprint_cells
from smartpack.sim.assortments import workload_set
from smartpack.sim.sweep import Task, run_task
from smartpack.sim.world import PlacedBox

sys.path.insert(0, str(Path(__file__).resolve().parent))

def box_cover(shape: tuple[int, int], resolution_m: float, box, grow_m: float) -> np.ndarray:
    """(rows, cols) bool: the cells whose square meets ``box``'s footprint (a ``PlacedBox``) grown by ``grow_m``.

    The rotated footprint against each cell's square projected on the box's axes: at a turned box's
    corners it covers a few cells more than ``World.heightmap``, which also tests the box's
    axis-aligned extent."""
    rows, cols = shape
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    centres_x, centres_y = (np.arange(cols) + 0.5) * resolution_m, (np.arange(rows) + 0.5) * resolution_m
    X, Y = np.meshgrid(centres_x - box.x_m, centres_y - box.y_m)
    u, v = X * c + Y * s, -X * s + Y * c
    half_cell = resolution_m / 2 * (abs(c) + abs(s))  # the cell square's half extent along the box's axes
    return (np.abs(u) < box.sx_m / 2 + grow_m + half_cell) & (np.abs(v) < box.sy_m / 2 + grow_m + half_cell)


def memory_grid(seen: np.ndarray, memory: np.ndarray, placed_since, resolution_m: float, grow_m: float) -> np.ndarray:
    """(rows, cols) metres, -inf where no frame saw the cell and no box covers it (module docstring).

    ``seen``: the new frame's highest point per cell (-inf where none fell); ``memory``: the last
    such grid (all -inf for an empty crate); ``placed_since``: the boxes put in since that frame.
    """
    old = memory.copy()
    for box in placed_since:
        cover = box_cover(seen.shape, resolution_m, box, grow_m)
        old[cover] = np.maximum(np.where(np.isfinite(old[cover]), old[cover], 0.0), box.z_bottom_m + box.sz_m)
    return np.where(np.isfinite(seen), seen, old)


class MemorySensing:
    """Replaces the simulation's ``sense`` with the memory map, one crate (``World``) at a time; ``planned``:
    the boxes placed since the last frame as their planner planned them (every planner is wrapped to say)."""

    def __init__(self, planned: bool = False):
        self.world = None
        self.memory: np.ndarray | None = None
        self.boxes = 0
        self.planned, self.plan = planned, None
        self._sense = packing_mod.sense
        self._planners = dict(PLANNERS)

    @contextmanager
    def installed(self):
        """``pack_container`` and ``pack_order`` sense through this object inside the block."""
        packing_mod.sense = orders_mod.sense = self.sense
        if self.planned:
            PLANNERS.update({name: self._recording(f) for name, f in self._planners.items()})
        try:
            yield self
        finally:
            packing_mod.sense = orders_mod.sense = self._sense
            PLANNERS.update(self._planners)

    def _recording(self, plan):
        def planned(hm, item, config, rng=None, goods=()):
            p = plan(hm, item, config, rng, goods)
            self.plan = p if p else None
            return p
        return planned

    def placed_since(self, world) -> list:
        """The boxes put in since the last frame: as placed, or as planned (the last plan made)."""
        new = world.boxes[self.boxes:]
        if not self.planned or not new:
            return list(new)
        p = self.plan
        return [] if p is None else [PlacedBox(p.w_m, p.h_m, p.d_m, p.x_m, p.y_m, p.h_thres_m, p.yaw_rad)]

    def sense(self, world, camera, config) -> HeightMap:
        """The memory map of ``world`` seen by ``camera`` (the simulation's own map without a camera)."""
        if camera is None:
            return self._sense(world, camera, config)
        r = config.planning.resolution_m
        size = tuple(config.container.inner_size_m)
        seen = frame_grid(camera.render(world.shapes()), config)
        if world is not self.world:
            self.world, self.memory, self.boxes = world, np.full_like(seen, -np.inf), 0
        self.memory = memory_grid(seen, self.memory, self.placed_since(world), r, config.planning.margin_m)
        self.boxes, self.plan = len(world.boxes), None
        return heightmap_from_grid(self.memory, size, r)


def run_with_memory(module: str, argv: list[str]) -> int:
    """``module``'s ``main(argv)`` (``bench_generalise`` or ``bench_shelf``) with the memory map, one process.

    ``argv`` may hold ``--poses placed|planned``; it must say ``--sensing rendered`` (with the exact map
    there is no frame to remember) and must not name ``--jobs`` or ``--ray-address`` (other processes
    would sense without the memory). The JSON written (``--json``) records ``"map": "memory"`` and the poses.
    """
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--poses", default="placed")
    pre.add_argument("--sensing", default=None)
    pre.add_argument("--json", default=None)
    pre.add_argument("--jobs", default=None)
    pre.add_argument("--ray-address", default=None)
    known, _ = pre.parse_known_args(argv)
    if known.poses not in ("placed", "planned") or known.poses == "planned" and module != "bench_generalise":
        return _fail(f"--poses: expected placed, or planned for generalise, got {known.poses!r}")
    if known.sensing != "rendered":
        return _fail("--sensing: the memory map needs rendered frames: say --sensing rendered")
    for option, given in (("--jobs", known.jobs), ("--ray-address", known.ray_address)):
        if given is not None:
            return _fail(f"{option}: the memory map replaces the sensing in this process only; the run takes one")
    rest = [a for k, a in enumerate(argv) if not (a.startswith("--poses") or k and argv[k - 1] == "--poses")]
    bench = __import__(module)
    with MemorySensing(planned=known.poses == "planned").installed():
        rc = bench.main([*rest, "--jobs", "1"])
    if rc == 0 and known.json:
        path = Path(known.json)
        run = json.loads(path.read_text())
        run.update(map="memory", poses=known.poses)
        path.write_text(json.dumps(run, indent=1))
    return rc


def _fail(message: str) -> int:
    print(f"map_memory.py: {message}", file=sys.stderr)
    return 2


class CloseCheck:
    """Wraps ``smart``: at each crate it closes, the same planner on the exact map (module docstring)."""

    def __init__(self):
        self.rows: list[dict] = []
        self.plan = PLANNERS["smart"]
        self._sense = packing_mod.sense
        self.world = self.seen = None

    @contextmanager
    def installed(self):
        """``pack_container`` senses and plans ``smart`` through this object inside the block."""
        packing_mod.sense, PLANNERS["smart"] = self.sense, self.wrapped
        try:
            yield self
        finally:
            packing_mod.sense, PLANNERS["smart"] = self._sense, self.plan

    def sense(self, world, camera, config) -> HeightMap:
        """The station's map of the rendered frame (``heightmap_from_grid``), keeping the frame's grid."""
        self.world, self.seen = world, frame_grid(camera.render(world.shapes()), config)
        return heightmap_from_grid(self.seen, tuple(config.container.inner_size_m), config.planning.resolution_m)

    def wrapped(self, hm, item, config, rng=None, goods=()):
        """``smart``'s plan; when it finds none, the same call on the exact map, logged in ``rows``."""
        p = self.plan(hm, item, config, rng, goods)
        if not p:
            exact = self.world.heightmap(hm.resolution_m)
            q = self.plan(exact, item, config, rng, goods)
            row = {"item": item.name, "occupancy": self.world.occupancy(), "fits_exact": bool(q)}
            if q:
                row.update(self.blocking(hm, exact, item, q, config.margin_m))
            self.rows.append(row)
        return p

    def blocking(self, hm, exact, item, q, margin_m: float) -> dict:
        """Cells of ``q``'s grown footprint that ``hm`` reads over 5 mm above ``q``'s rest, and of them the unseen."""
        r = hm.resolution_m
        sx, sy = (item.w_m, item.h_m) if abs(math.sin(q.yaw_rad)) < 0.5 else (item.h_m, item.w_m)
        kx, ky = footprint_cells(sx, margin_m, r), footprint_cells(sy, margin_m, r)
        j = min(max(int(round((q.x_m - sx / 2 - margin_m) / r)), 0), hm.shape[1] - kx)
        i = min(max(int(round((q.y_m - sy / 2 - margin_m) / r)), 0), hm.shape[0] - ky)
        high = hm.heights_m[i:i + ky, j:j + kx] > q.h_thres_m + 0.005
        unseen = ~np.isfinite(self.seen[i:i + ky, j:j + kx])
        return {"cells_high": int(high.sum()), "cells_high_unseen": int((high & unseen).sum())}


def closes(containers: int, seed: int) -> list[dict]:
    """The tuning set's closes of ``smart`` told nothing on rendered frames, each checked on the exact map."""
    check = CloseCheck()
    with check.installed():
        for w in workload_set("tuning"):
            for c in range(containers):
                run_task(Task(w, c, ("smart:none",), knowledge="none", sensing="rendered", seed=seed))
    return check.rows


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in ("generalise", "shelf"):
        return run_with_memory({"generalise": "bench_generalise", "shelf": "bench_shelf"}[argv[0]], argv[1:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mode", choices=("generalise", "shelf", "closes"))
    parser.add_argument("--containers", type=int, default=6, help="closes: containers per tuning assortment")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.containers < 1:
        parser.exit(2, f"map_memory.py: --containers: expected at least 1, got {args.containers}\n")
    rows = closes(args.containers, args.seed)
    fits = [r for r in rows if r["fits_exact"]]
    high = sum(r["cells_high"] for r in fits)
    unseen = sum(r["cells_high_unseen"] for r in fits)
    print(f"closes: {len(rows)}; the item fits the exact map in {len(fits)} of them")
    print(f"cells of those exact placements read over 5 mm above their rest: {high}, of them unseen: {unseen}"
          f" ({unseen / max(high, 1):.0%}); closes where most are unseen: "
          f"{sum(2 * r['cells_high_unseen'] > r['cells_high'] for r in fits)}")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
