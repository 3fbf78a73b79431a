"""What the dashboard draws, computed without a browser."""

import math

import numpy as np

from app import scene
from smartpack.measure import ObjectMeasurement
from smartpack.sim.d435 import SimulatedD435
from smartpack.sim.world import World, crate_shapes
from smartpack.station import StationConfig


def test_container_cloud_lies_in_the_container_frame():
    cfg = StationConfig()
    cc = cfg.container_camera
    cam = SimulatedD435(cc.intrinsics.to_intrinsics(), cc.T, rng=0)
    frame = cam.render(crate_shapes(cfg.container.inner_size_m))
    pts, rgb = scene.container_cloud(frame, cfg)
    assert 10_000 < len(pts) <= scene.MAX_POINTS and rgb.shape == (len(pts), 3)
    L, W, H = cfg.container.inner_size_m
    inside = (pts[:, 0] > 0.02) & (pts[:, 0] < L - 0.02) & (pts[:, 1] > 0.02) & (pts[:, 1] < W - 0.02)
    assert np.median(np.abs(pts[inside, 2])) < 0.003  # the floor is at z = 0


def test_rectangle_corners_span_w_and_h():
    m = ObjectMeasurement(0, w_m=0.2, h_m=0.1, d_m=0.1, phi_rad=math.radians(30), center_x_m=0.01,
                          center_y_m=-0.02, z_bottom_m=0.9)
    c = scene.rectangle_corners_camera(m)
    assert abs(np.linalg.norm(c[1] - c[0]) - 0.2) < 1e-12
    assert abs(np.linalg.norm(c[2] - c[1]) - 0.1) < 1e-12
    np.testing.assert_allclose(c.mean(axis=0), [0.01, -0.02, 0.9])
    assert scene.closed_polyline_segments(c).shape == (4, 2, 3)


def test_heightmap_surface_follows_the_heights():
    cfg = StationConfig()
    world = World(cfg.container.inner_size_m)
    from smartpack.sim.world import PlacedBox

    world.add(PlacedBox(0.2, 0.1, 0.05, 0.1, 0.05, 0.0))
    hm = world.heightmap(0.002)
    v, f, c = scene.heightmap_surface(hm, cell_m=0.01)
    assert f.max() < len(v) and c.shape == (len(v), 3)
    assert abs(v[:, 2].max() - 0.052) < 1e-6  # 50 mm box, drawn 2 mm above
    img = scene.heightmap_image(hm)
    assert img.shape[2] == 3 and img.dtype == np.uint8


def test_outline_has_twelve_edges():
    assert scene.container_outline_segments(StationConfig()).shape == (12, 2, 3)
