"""Height map geometry (Algorithm 2 steps 1-2) against scenes rendered with the D435 simulator."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from smartpack.geometry import DepthFrame, make_T
from smartpack.heightmap import HeightMap, build_heightmap, fill_holes, grid_shape, heightmap_from_points
from smartpack.sim.d435 import SimulatedD435
from smartpack.sim.world import PlacedBox, World
from smartpack.station import StationConfig

CRATE = (0.6, 0.4, 0.3)


def look_at(position, target) -> np.ndarray:
    """T_container_camera of a camera at ``position`` looking at ``target`` (OpenCV axes)."""
    p, t = np.asarray(position, float), np.asarray(target, float)
    f = (t - p) / np.linalg.norm(t - p)
    right = np.cross(f, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(f, right)
    return make_T(np.column_stack([right, down, f]), p)


def with_camera(config: StationConfig, T: np.ndarray) -> StationConfig:
    cam = dataclasses.replace(config.container_camera, T_container_camera=tuple(map(tuple, T.tolist())))
    return dataclasses.replace(config, container_camera=cam)


def render(config: StationConfig, world: World, seed: int = 7) -> DepthFrame:
    cc = config.container_camera
    return SimulatedD435(cc.intrinsics.to_intrinsics(), cc.T, rng=seed).render(world.shapes())


def test_empty_crate_is_flat_floor(config):
    hm = build_heightmap(render(config, World(CRATE)), config)
    assert hm.shape == grid_shape(CRATE, config.planning.resolution_m) == (200, 300)
    assert np.median(np.abs(hm.heights_m)) < 0.002
    assert np.percentile(hm.heights_m, 99) < 0.006  # walls' inner faces do not leak into the border


@pytest.mark.parametrize("tilted", [False, True], ids=["straight-down", "tilted"])
def test_box_of_known_height(config, tilted):
    world = World(CRATE, [PlacedBox(0.20, 0.12, 0.120, 0.35, 0.22, 0.0)])
    if tilted:  # above the +y wall's rim, 0.5 m out, looking at the crate's middle: ~35 deg off vertical
        config = with_camera(config, look_at((0.30, 0.70, 0.80), (0.30, 0.20, 0.05)))
    hm = build_heightmap(render(config, world), config)
    truth = world.heightmap(hm.resolution_m).heights_m
    r = hm.resolution_m
    top = hm.heights_m[int(0.17 / r):int(0.27 / r), int(0.27 / r):int(0.43 / r)]  # 10 mm inside the top's edges
    assert abs(float(np.median(top)) - 0.120) < 0.002
    assert np.percentile(np.abs(top - 0.120), 95) < 0.004
    # Floor far from the box (and from what it hides from the camera) is at zero.
    floor = hm.heights_m[0:int(0.06 / r), :]  # the tilted camera cannot see the floor from y = 65 to 160 mm
    assert np.percentile(np.abs(floor), 95) < 0.004
    # The box's outline: cells above half its height cover its footprint to within a few percent.
    raised = hm.heights_m > 0.06
    inter = (raised & (truth > 0.06)).sum() / (truth > 0.06).sum()
    assert inter > 0.97
    # Whatever the camera cannot see is interpolated, never a hole; nothing sinks below the truth.
    assert np.all(np.isfinite(hm.heights_m))
    assert np.percentile(truth - hm.heights_m, 99.5) < 0.005


def test_box_against_wall_shows_no_gap_at_the_wall(config):
    world = World(CRATE, [PlacedBox(0.15, 0.10, 0.08, 0.075, 0.20, 0.0)])
    hm = build_heightmap(render(config, world), config)
    r = hm.resolution_m
    border = hm.heights_m[int(0.17 / r):int(0.23 / r), 0:3]
    assert np.all(np.abs(border - 0.08) < 0.006)


def test_box_in_a_corner_does_not_spread_along_the_walls(config):
    # The band along the walls has no points; filled as an ordinary hole it took the mean of the box
    # and the floor and grew a ramp along both walls past the box's corners.
    world = World(CRATE, [PlacedBox(0.15, 0.10, 0.12, 0.075, 0.05, 0.0)])
    hm = build_heightmap(render(config, world), config)
    r = hm.resolution_m
    band = int(round(0.010 / r))
    along_x0 = hm.heights_m[int(0.106 / r):int(0.140 / r), :band]  # the x = 0 wall, past the box's +y side
    along_y0 = hm.heights_m[:band, int(0.156 / r):int(0.190 / r)]  # the y = 0 wall, past its +x side
    assert along_x0.max() < 0.006 and along_y0.max() < 0.006
    top_at_walls = hm.heights_m[int(0.01 / r):int(0.09 / r), :band]
    assert np.all(np.abs(top_at_walls - 0.12) < 0.006)


def test_points_on_the_grid():
    # Two points per cell at known heights: each cell keeps the higher one; no filtering artefacts on flat data.
    r = 0.005
    rows, cols = grid_shape(CRATE, r)
    jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
    x, y = (jj.ravel() + 0.5) * r, (ii.ravel() + 0.5) * r
    z = np.where(x < 0.3, 0.05, 0.10)
    pts = np.concatenate([np.column_stack([x, y, z]), np.column_stack([x, y, z - 0.01])])
    hm = heightmap_from_points(pts, CRATE, r, wall_band_m=0.0)
    assert hm.heights_m.dtype == np.float32
    np.testing.assert_allclose(hm.heights_m[:, :58], 0.05, atol=1e-6)
    np.testing.assert_allclose(hm.heights_m[:, 62:], 0.10, atol=1e-6)


def test_holes_are_filled_from_neighbours():
    values = np.zeros((20, 30), np.float32)
    known = np.ones_like(values, bool)
    values[:, 15:] = 1.0
    known[5:15, 10:20] = False
    out = fill_holes(values, known)
    assert np.all(np.isfinite(out)) and out.min() >= 0 and out.max() <= 1
    assert out[10, 10] < 0.2 and out[10, 19] > 0.8  # each side takes its neighbours' value


@pytest.mark.parametrize(
    "heights, match",
    [
        (np.zeros((0, 0), np.float32), "non-empty"),
        (np.full((200, 300), np.nan, np.float32), "finite"),
        (np.zeros((10, 10), np.float32), "shape"),
    ],
    ids=["empty", "nan", "wrong-shape"],
)
def test_bad_height_maps_are_refused(heights, match):
    with pytest.raises(ValueError, match=match):
        HeightMap(heights, 0.002, CRATE)


def test_frame_with_no_points_inside_the_container(config):
    intr = config.container_camera.intrinsics.to_intrinsics()
    empty = DepthFrame(np.zeros((intr.height, intr.width), np.uint16), intr, 0.001)
    with pytest.raises(ValueError, match="no valid pixels"):
        build_heightmap(empty, config)
    far = DepthFrame(np.full((intr.height, intr.width), 100, np.uint16), intr, 0.001)  # 0.1 m: above the crate
    with pytest.raises(ValueError, match="no depth points inside the container"):
        build_heightmap(far, config)
