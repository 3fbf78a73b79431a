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


def test_memory_grid_keeps_unseen_cells_and_raises_them_under_new_boxes():
    seen = np.full((4, 6), 0.01)
    seen[:, 3:] = -np.inf  # the new frame misses the right half
    memory = np.full((4, 6), -np.inf)
    memory[:, 4] = 0.02  # an earlier frame saw column 4, not 3 or 5
    box = PlacedBox(2 * R, 4 * R, 0.1, 5.5 * R, 2 * R, 0.0)  # over column 5 only
    out = bench.memory_grid(seen, memory, [box], R, grow_m=0.0)
    assert np.all(out[:, :3] == 0.01)  # seen: the new frame
    assert np.all(np.isneginf(out[:, 3]))  # never seen, no box: left to the neighbour fill
    assert np.all(out[:, 4] == pytest.approx(0.1))  # the box's square meets column 4's cells too
    assert np.all(out[:, 5] == pytest.approx(0.1))  # unseen since, under the box: its top
    # a seen cell keeps the frame's reading even where memory says otherwise
    assert np.all(bench.memory_grid(seen, np.full((4, 6), 0.5), [], R, 0.0)[:, :3] == 0.01)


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


def test_jobs_are_refused(capsys):
    assert bench.main(["generalise", "--jobs", "2"]) == 2
    assert "one process" in capsys.readouterr().err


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
    assert PLANNERS["smart"] is plain  # restored
    assert (box.x_m, box.y_m, box.yaw_rad, box.z_bottom_m + box.sz_m) == (p.x_m, p.y_m, p.yaw_rad, p.h_thres_m + 0.05)
