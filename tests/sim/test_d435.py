"""The simulated D435 against the sensor's documented behaviour."""

import numpy as np
import pytest

from smartpack.depth_noise import D435_BASELINE_M, D435_SUBPIXEL_RMS_PX, depth_rms_m
from smartpack.geometry import make_T
from smartpack.sim.d435 import D435Model, SimulatedD435
from smartpack.sim.scene import Box
from smartpack.station import D435_INTRINSICS_1280 as K

FLAT = np.eye(3)


def wall(z_m: float) -> Box:
    """A wall facing the camera, 3 m x 2 m, its near face at ``z_m``."""
    return Box((3.0, 2.0, 0.01), make_T(FLAT, [0.0, 0.0, z_m + 0.005]))


@pytest.mark.parametrize("z_m", [0.6, 1.0, 1.5])
def test_depth_noise_follows_the_datasheet_formula(z_m):
    cam = SimulatedD435(K, np.eye(4), rng=0)
    z = cam.render([wall(z_m)]).depth_m[200:500, 400:900]
    hot = np.abs(z - z_m) > 0.05  # rare hot-noise pixels, a random depth each
    assert hot.sum() < 1e-3 * z.size
    z = z[(z > 0) & ~hot]
    expected_rms = z_m**2 * 0.08 / (K.fx * 0.050)  # the datasheet's formula with its 0.08 px and 50 mm
    # ... is the one noise model calibration and measurement use
    assert depth_rms_m(z_m, K.fx, D435_BASELINE_M, D435_SUBPIXEL_RMS_PX) == pytest.approx(expected_rms, rel=1e-12)
    assert abs(z.mean() - z_m) < 0.002
    assert z.std() == pytest.approx(expected_rms, rel=0.2)


def test_disparity_is_quantised_to_a_32nd_pixel():
    model = D435Model(subpixel_rms_px=0.0)
    cam = SimulatedD435(K, np.eye(4), model=model, rng=0)
    z = cam.render([Box((3, 2, 0.01), make_T(FLAT, [0, 0, 1.0]) @ make_T(np.eye(3), [0, 0, 0]))]).depth_m
    disparity = K.fx * 0.050 / z[z > 0]
    steps = disparity * 32
    # Depth is stored in whole millimetres, so the steps are only near-integers.
    assert np.abs(steps - np.round(steps)).max() < 32 * K.fx * 0.05 / 1.0**2 * 0.0005 + 1e-3


def test_left_edge_has_the_invalid_band():
    z_m = 1.0
    cam = SimulatedD435(K, np.eye(4), rng=0)
    valid = cam.render([wall(z_m)]).depth_raw[100:600] > 0
    band_px = K.fx * 0.050 / z_m  # the right imager does not see this far left
    cols_valid = valid.mean(axis=0)
    assert cols_valid[: int(band_px) - 3].max() == 0.0
    assert cols_valid[int(band_px) + 3 :].min() > 0.95


def test_foreground_casts_a_shadow_on_its_left():
    cam = SimulatedD435(K, np.eye(4), rng=0)
    box = Box((0.1, 0.1, 0.1), make_T(FLAT, [0.0, 0.0, 0.55]))
    raw = cam.render([box, wall(1.2)]).depth_raw
    row = raw[int(K.ppy)]
    u_left_edge = int(K.ppx - 0.05 / 0.5 * K.fx)  # left edge of the box's near face
    # Background just left of the box is hidden from the right imager: a run of zeros.
    shadow = row[u_left_edge - 40 : u_left_edge - 3]
    assert (shadow == 0).mean() > 0.8
    right_side = row[int(K.ppx + 0.05 / 0.5 * K.fx) + 5 : int(K.ppx + 0.05 / 0.5 * K.fx) + 40]
    assert (right_side > 0).mean() > 0.9


def test_no_return_nearer_than_the_minimum_range():
    cam = SimulatedD435(K, np.eye(4), rng=0)
    raw = cam.render([wall(0.2)]).depth_raw
    assert np.count_nonzero(raw) < 1e-4 * raw.size  # hot-noise pixels only


def test_edges_get_flying_pixels_dropouts_and_fattening():
    box = Box((0.2, 0.2, 0.05), make_T(FLAT, [0.0, 0.0, 0.825]))
    ideal = SimulatedD435(K, np.eye(4), model=D435Model().ideal, rng=0).render([box, wall(1.2)]).depth_m
    real = SimulatedD435(K, np.eye(4), rng=0).render([box, wall(1.2)]).depth_m
    between = (real > 0.81) & (real < 1.19) & ((ideal < 0.81) | (ideal > 1.19))
    assert between.sum() > 50  # flying pixels between the two surfaces
    fattened = (real > 0.79) & (real < 0.81) & (ideal > 1.19)
    assert fattened.sum() > 50
    ideal_fg = (ideal > 0.79) & (ideal < 0.81)
    assert fattened.sum() < 0.6 * (ideal_fg.sum() ** 0.5) * 4  # at most ~1 px around the outline


def test_intrinsics_are_not_centred():
    assert (K.ppx, K.ppy) != (K.width / 2, K.height / 2)


def test_rendering_is_reproducible_with_a_seed():
    a = SimulatedD435(K, np.eye(4), rng=7).render([wall(1.0)]).depth_raw
    b = SimulatedD435(K, np.eye(4), rng=7).render([wall(1.0)]).depth_raw
    c = SimulatedD435(K, np.eye(4), rng=8).render([wall(1.0)]).depth_raw
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_a_frame_cast_in_slices_is_the_frame_cast_at_once(monkeypatch):
    """The rays go to open3d in slices (so the GIL is free between them); every ray's result is the same."""
    import smartpack.sim.d435 as d435

    scene = [wall(1.2), Box((0.2, 0.2, 0.3), make_T(FLAT, [0.05, 0.0, 0.9]))]  # a box in front: occlusion shadows
    assert 4 * d435.RAYS_PER_CALL < K.width * K.height  # many slices a frame
    sliced = SimulatedD435(K, np.eye(4), rng=0).render(scene)
    monkeypatch.setattr(d435, "RAYS_PER_CALL", K.width * K.height)
    whole = SimulatedD435(K, np.eye(4), rng=0).render(scene)
    assert np.array_equal(sliced.depth_raw, whole.depth_raw)
    assert (sliced.depth_raw == 0).sum() > 1000  # the shadows and the invalid band: test_occlusions had work
