import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from smartpack.geometry import (
    DepthFrame,
    Intrinsics,
    check_transform,
    deproject,
    depth_to_points,
    invert_T,
    make_T,
    project,
    rot_x,
    rot_y,
    rot_z,
    transform_points,
)

K = Intrinsics(1280, 720, 642.6, 641.9, 637.4, 361.8)
angles = st.floats(-math.pi, math.pi)


@given(u=st.floats(0, 1279), v=st.floats(0, 719), z=st.floats(0.1, 10.0))
def test_deproject_then_project_returns_the_pixel(u, v, z):
    p = deproject(K, np.array([u]), np.array([v]), np.array([z]))
    assert p[0, 2] == pytest.approx(z)
    np.testing.assert_allclose(project(K, p)[0], [u, v], atol=1e-6)


@given(a=angles, b=angles, c=angles, t=st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_invert_T_composes_to_identity(a, b, c, t):
    T = make_T(rot_z(a) @ rot_y(b) @ rot_x(c), np.array(t))
    np.testing.assert_allclose(invert_T(T) @ T, np.eye(4), atol=1e-9)
    pts = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(transform_points(invert_T(T), transform_points(T, pts)), pts, atol=1e-9)


def test_depth_to_points_keeps_valid_pixels_only():
    raw = np.zeros((720, 1280), np.uint16)
    raw[361, 637] = 1000  # near the principal point
    frame = DepthFrame(raw, K, 0.001)
    pts = depth_to_points(frame)
    assert pts.shape == (1, 3)
    np.testing.assert_allclose(pts[0], [(637 - K.ppx) / K.fx, (361 - K.ppy) / K.fy, 1.0], rtol=1e-6)


@pytest.mark.parametrize(
    ("raw", "match"),
    [
        (np.zeros((720, 1280), np.float32), "uint16"),
        (np.zeros((720, 1280, 3), np.uint16), "2-D uint16"),
        (np.zeros((480, 640), np.uint16), r"expected shape \(720, 1280\)"),
        ([[0]], "uint16"),
    ],
)
def test_depth_frame_rejects_wrong_arrays(raw, match):
    with pytest.raises(ValueError, match=match):
        DepthFrame(raw, K, 0.001)


def test_depth_frame_rejects_bad_scale():
    with pytest.raises(ValueError, match="positive depth scale"):
        DepthFrame(np.zeros((720, 1280), np.uint16), K, 0.0)


def test_intrinsics_hold_float32_values_like_the_sdk():
    assert K.fx == float(np.float32(642.6))
    with pytest.raises(ValueError, match="focal"):
        Intrinsics(10, 10, 0.0, 1.0, 5, 5)


@pytest.mark.parametrize(
    ("T", "match"),
    [
        (np.eye(3), "4x4"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "rotation"),
        (np.vstack([np.eye(4)[:3], [0, 0, 1, 1]]), "last row"),
        (np.full((4, 4), np.nan), "finite"),
    ],
)
def test_check_transform_rejects(T, match):
    with pytest.raises(ValueError, match=match):
        check_transform(T)
