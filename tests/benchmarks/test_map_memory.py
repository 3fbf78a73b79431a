"""benchmarks/map_memory.py: the memory map keeps what earlier frames saw and raises it under placed boxes."""

from __future__ import annotations

import numpy as np
import pytest

from smartpack.heightmap import build_heightmap
from smartpack.sim import packing
from smartpack.sim.packing import container_camera
from smartpack.sim.world import PlacedBox, World
from tests.helpers import load_bench

bench = load_bench("map_memory")
R = 0.002


def test_box_cover_is_the_grown_footprint():
    cover = bench.box_cover((200, 300), R, PlacedBox(0.100, 0.060, 0.05, 0.30, 0.20, 0.0), grow_m=0.005)
    rows, cols = np.nonzero(cover)
    # x in [0.245, 0.355] m, y in [0.165, 0.235] m: the cells whose square meets it
    assert (cols.min(), cols.max(), rows.min(), rows.max()) == (122, 177, 82, 117)
    # turned 90 degrees: the sides swap, and a cell counts when its square (projected) meets the footprint
    turned = bench.box_cover((200, 300), R, PlacedBox(0.100, 0.060, 0.05, 0.30, 0.20, 0.0, np.pi / 2), grow_m=0.005)
    rows, cols = np.nonzero(turned)
    assert (cols.min(), cols.max(), rows.min(), rows.max()) == (132, 167, 72, 127)
    # turned 45 degrees: a diamond, wider than the box along x and y, and its cells' corners cut off
    diamond = bench.box_cover((200, 300), R, PlacedBox(0.100, 0.100, 0.05, 0.30, 0.20, 0.0, np.pi / 4), grow_m=0.0)
    rows, cols = np.nonzero(diamond)
    half_diagonal_cells = 0.05 * np.sqrt(2) / R
    assert cols.max() - cols.min() + 1 == pytest.approx(2 * half_diagonal_cells, abs=3)
    assert not diamond[75, 125] and diamond[100, 150]  # a corner of the box's axis-aligned extent: outside
    # The cell at (row 118, col 168), centre 37 mm past the box's centre along x and y, lies 52.33 mm out along
    # the box's axis: inside 50 + 1.1 mm grown + the turned cell's half extent (1.41 mm), outside with 1 mm.
    grown = bench.box_cover((200, 300), R, PlacedBox(0.100, 0.100, 0.05, 0.30, 0.20, 0.0, np.pi / 4), grow_m=0.0011)
    assert grown[118, 168] and not grown[119, 169]


def test_memory_grid_keeps_unseen_cells_and_raises_them_under_new_boxes():
    seen = np.full((4, 8), 0.01)
    seen[:, 3:] = -np.inf  # the new frame misses columns 3-7
    memory = np.full((4, 8), -np.inf)
    memory[:, 4] = 0.02  # an earlier frame saw column 4
    memory[:, 7] = 0.30  # and column 7, higher than the box that now covers it
    box = PlacedBox(1.8 * R, 4 * R, 0.1, 6 * R, 2 * R, 0.0)  # x in [5.1R, 6.9R]: columns 5 and 6
    out = bench.memory_grid(seen, memory, [box], R, grow_m=0.0)
    assert np.all(out[:, :3] == 0.01)  # seen: the new frame
    assert np.all(np.isneginf(out[:, 3]))  # never seen, no box: left to the neighbour fill
    assert np.all(out[:, 4] == pytest.approx(0.02))  # unseen now: what the earlier frame saw
    assert np.all(out[:, 5:7] == pytest.approx(0.1))  # unseen since, under the box: its top
    lower = PlacedBox(1.8 * R, 4 * R, 0.1, 7.5 * R, 2 * R, 0.0)  # over column 7 (and 6), lower than the memory
    assert np.all(bench.memory_grid(seen, memory, [lower], R, 0.0)[:, 7] == pytest.approx(0.30))
    # a seen cell keeps the frame's reading even where memory says otherwise
    assert np.all(bench.memory_grid(seen, np.full((4, 8), 0.5), [], R, 0.0)[:, :3] == 0.01)


@pytest.mark.rendering  # the simulated D435, through the library's container_camera
def test_memory_map_reads_the_floor_a_tall_box_hides(config):
    camera = container_camera(config, "rendered", np.random.default_rng(3))
    sensing = bench.MemorySensing()
    world = World(tuple(config.container.inner_size_m))
    with sensing.installed():
        assert packing.sense == sensing.sense
        empty = packing.sense(world, camera, config)
        box = PlacedBox(0.08, 0.08, 0.25, 0.52, 0.32, 0.0)  # tall, near a corner: it hides the floor beyond
        world.add(box)
        remembered = packing.sense(world, camera, config)
    assert packing.sense != sensing.sense  # restored
    station = build_heightmap(camera.render(world.shapes()), config)
    exact = world.heightmap(R).heights_m
    floor = (exact == 0) & ~bench.box_cover(exact.shape, R, box, 0.012)  # off the box, its margin and edge
    assert np.percentile(np.abs(empty.heights_m), 99) < 0.006
    # On the floor beyond the box the station's map reads phantom height where the memory map reads the floor.
    phantom = floor & (station.heights_m > 0.02)
    assert phantom.sum() > 100
    assert np.percentile(remembered.heights_m[phantom], 95) < 0.01
    top = exact > 0.2
    assert np.median(remembered.heights_m[top]) == pytest.approx(0.25, abs=0.003)


@pytest.mark.parametrize("argv, message", [
    (["generalise", "--sensing", "rendered", "--jobs", "2"], "--jobs: the memory map replaces the sensing"),
    (["generalise", "--sensing", "rendered", "--ray-address", "auto"], "--ray-address: the memory map"),
    (["generalise", "--set", "tuning"], "--sensing: the memory map needs rendered frames"),
    (["shelf", "--sensing", "rendered", "--poses", "planned"], "--poses: expected placed, or planned for generalise"),
    (["generalise", "--sensing", "rendered", "--poses=sideways"], "--poses: expected placed"),
])
def test_runs_it_cannot_make_are_refused(argv, message, capsys):
    assert bench.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"map_memory.py: {message}")


def test_blocking_counts_the_high_cells_and_the_unseen_ones():
    from smartpack.domain import Item, Placement
    from smartpack.heightmap import HeightMap

    heights = np.zeros((100, 150), np.float32)
    heights[10:12, 20:23] = 0.02  # 6 cells read high under the placement, 2 of them unseen
    seen = np.zeros((100, 150))
    seen[10, 20:22] = -np.inf
    seen[50, 50] = -np.inf  # unseen but not high: not counted
    check = bench.CloseCheck()
    check.seen = seen
    q = Placement(0.06, 0.04, 0.0, 0.0, 0.0, 0.1, 0.06, 0.05)  # x in [0.01, 0.11], y in [0.01, 0.07]
    out = check.blocking(HeightMap(heights, R, (0.3, 0.2, 0.3)), None, Item(0.1, 0.06, 0.05), q, margin_m=0.005)
    assert out == {"cells_high": 6, "cells_high_unseen": 2}


def test_planned_poses_come_from_the_last_plan(config):
    from smartpack.domain import Item
    from smartpack.planning import PLANNERS

    plain = PLANNERS["smart"]
    sensing = bench.MemorySensing(planned=True)
    world = World(tuple(config.container.inner_size_m))
    with sensing.installed():
        assert PLANNERS["smart"] is not plain
        p = PLANNERS["smart"](world.heightmap(R), Item(0.12, 0.08, 0.05, "box"), config.planning)
        assert sensing.placed_since(world) == []  # planned, not yet put in
        world.add(PlacedBox(0.12, 0.08, 0.05, p.x_m + 0.002, p.y_m, 0.0, p.yaw_rad + 0.03))  # put in with an error
        (box,) = sensing.placed_since(world)
        sensing.world, sensing.boxes = world, len(world.boxes)  # as sense leaves it after a frame
        assert sensing.placed_since(world) == []  # nothing new since that frame
        assert sensing.placed_since(World(world.container_size_m)) == []  # a new crate: nothing placed
    assert PLANNERS["smart"] is plain  # restored
    assert (box.x_m, box.y_m, box.yaw_rad, box.z_bottom_m + box.sz_m) == (p.x_m, p.y_m, p.yaw_rad, p.h_thres_m + 0.05)
