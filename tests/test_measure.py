"""Algorithm 1 on simulated frames of known boxes and cylinders."""

import dataclasses
import math

import numpy as np
import pytest

from smartpack.geometry import DepthFrame, make_T
from smartpack.measure import (
    NO_FRAME,
    NO_OBJECT,
    OUT_OF_FRAME,
    fuse_measurements,
    measure_object,
    measure_object_paper,
    pick_point_in_object,
)
from smartpack.sim.picker import BEVERAGES, HeldObject, random_held_object
from smartpack.sim.scene import Box

# The targets for the station measurement: a third of the paper's Table 1 errors.
TOL = {"w_mm": 1.5, "h_mm": 1.5, "d_mm": 1.0, "phi_deg": 1.0, "px_mm": 1.5, "py_mm": 1.5}


def errors(m, obj: HeldObject) -> dict:
    t = obj.truth(m.phi_rad)
    return {
        "w_mm": abs(m.w_m - t["w_m"]) * 1e3,
        "h_mm": abs(m.h_m - t["h_m"]) * 1e3,
        "d_mm": abs(m.d_m - t["d_m"]) * 1e3,
        "phi_deg": 0.0 if obj.shape == "cylinder" else abs(math.degrees(m.phi_rad - t["phi_rad"])),
        "px_mm": abs(m.px_m - t["px_m"]) * 1e3,
        "py_mm": abs(m.py_m - t["py_m"]) * 1e3,
    }


@pytest.mark.parametrize("kind", list(BEVERAGES))
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_station_measurement_within_a_third_of_the_paper(kind, seed, picker_camera, config):
    obj = random_held_object(kind, np.random.default_rng(seed), max_offset_m=0.030)
    m = measure_object(picker_camera.render(obj.shapes(config.picker.z_picker_m)), config)
    assert m, m.reason
    assert m.w_m >= m.h_m and -math.pi / 2 < m.phi_rad <= math.pi / 2
    errs = errors(m, obj)
    assert all(errs[k] <= TOL[k] for k in TOL), errs
    assert m.round == (obj.shape == "cylinder")


@pytest.mark.parametrize("kind", ["6-can multipack", "PET bottle 500 ml", "juice carton 200 ml"])
def test_off_axis_object_with_visible_side_faces(kind, picker_camera, config):
    # Picked 70 mm off its centre and swinging 1.5 deg: side faces show in the depth band.
    rng = np.random.default_rng(5)
    obj = dataclasses.replace(
        random_held_object(kind, rng), center_x_m=0.05, center_y_m=-0.05, tilt_rad=(0.026, -0.02)
    )
    frame = picker_camera.render(obj.shapes(config.picker.z_picker_m))
    m = measure_object(frame, config)
    assert m, m.reason
    errs = errors(m, obj)
    # The swing tips the bottom face: d and the centre move by up to offset * sin(tilt) ~ 2 mm.
    assert errs["w_mm"] < 1.5 and errs["h_mm"] < 1.5, errs
    assert errs["d_mm"] < 3.0 and errs["px_mm"] < 3.0 and errs["py_mm"] < 3.0, errs


def test_paper_variant_measures_roughly(picker_camera, config):
    obj = random_held_object("6-can multipack", np.random.default_rng(0))
    m = measure_object_paper(picker_camera.render(obj.shapes(config.picker.z_picker_m)), config)
    assert m, m.reason
    errs = errors(m, obj)
    # Within the paper's worst errors (Table 1), but far from the station's.
    assert errs["w_mm"] < 8 and errs["h_mm"] < 8 and errs["phi_deg"] < 6, errs


def test_station_beats_paper_variant_on_the_same_frames(picker_camera, config):
    rng = np.random.default_rng(11)
    paper, ours = [], []
    for kind in BEVERAGES:
        obj = random_held_object(kind, rng)
        frame = picker_camera.render(obj.shapes(config.picker.z_picker_m))
        paper.append(errors(measure_object_paper(frame, config), obj))
        ours.append(errors(measure_object(frame, config), obj))
    for key in ("w_mm", "h_mm", "px_mm", "py_mm"):
        assert np.mean([e[key] for e in ours]) < np.mean([e[key] for e in paper]) / 3, key


def test_fusing_frames_of_one_object(picker_camera, config):
    obj = random_held_object("coffee 4-pack tray", np.random.default_rng(3))
    frames = [picker_camera.render(obj.shapes(config.picker.z_picker_m)) for _ in range(5)]
    single = [measure_object(f, config) for f in frames]
    fused = fuse_measurements(single)
    assert fused
    e = errors(fused, obj)
    assert all(e[k] <= TOL[k] for k in TOL), e
    assert e["w_mm"] <= np.median([errors(m, obj)["w_mm"] for m in single]) + 0.1
    assert not fuse_measurements([measure_object(None, config)])


def test_pick_point_is_the_optical_axis_in_the_object_frame():
    # Object centre 30 mm right of the axis, w side along camera +y: the axis is at -30 mm along h.
    px, py = pick_point_in_object(0.03, 0.0, math.pi / 2)
    assert px == pytest.approx(0.0, abs=1e-12) and py == pytest.approx(0.03)


# --- error codes -------------------------------------------------------------------------------


@pytest.mark.parametrize("measure", [measure_object, measure_object_paper])
def test_no_frame(measure, config):
    assert measure(None, config).code == NO_FRAME


@pytest.mark.parametrize("measure", [measure_object, measure_object_paper])
def test_frame_of_zeros_is_unusable(measure, config):
    K = config.picker_camera.intrinsics.to_intrinsics()
    m = measure(DepthFrame(np.zeros((K.height, K.width), np.uint16), K, 0.001), config)
    assert m.code == NO_FRAME and not m and "valid pixels" in m.reason


@pytest.mark.parametrize("measure", [measure_object, measure_object_paper])
def test_nothing_held(measure, picker_camera, config):
    # Only the empty picker and the ceiling: nothing in the band.
    ceiling = Box((6, 4, 0.05), make_T(np.eye(3), [0, 0, 2.5]))
    arm = Box((0.06, 0.06, 0.5), make_T(np.eye(3), [0, 0, 1.27]))
    assert measure(picker_camera.render([ceiling, arm]), config).code == NO_OBJECT


def test_object_smaller_than_a_min(picker_camera, config):
    obj = HeldObject("pill box", "box", 0.015, 0.012, 0.02, 0.0, 0.0, 0.0)
    assert measure_object(picker_camera.render(obj.shapes(1.0)), config).code == NO_OBJECT
    tiny = dataclasses.replace(config, picker=dataclasses.replace(config.picker, a_min_m2=1e-4))
    assert measure_object(picker_camera.render(obj.shapes(1.0)), tiny)


@pytest.mark.parametrize("measure", [measure_object, measure_object_paper])
def test_object_cut_by_the_frame_border(measure, picker_camera, config):
    # A carton picked far off its centre, reaching past the right edge of the view.
    K = config.picker_camera.intrinsics.to_intrinsics()
    x_right_edge = (K.width - 1 - K.ppx) / K.fx * 0.85
    obj = HeldObject("carton", "box", 0.12, 0.08, 0.15, 0.0, x_right_edge - 0.04, 0.0)
    m = measure(picker_camera.render(obj.shapes(1.0)), config)
    assert m.code == OUT_OF_FRAME, m


def test_object_in_the_left_invalid_band(picker_camera, config):
    # Its left end lies in the ~40 px band where the D435 has no depth: cut off, not measurable.
    K = config.picker_camera.intrinsics.to_intrinsics()
    z = 0.85
    x_left_edge = (20 - K.ppx) / K.fx * z
    obj = HeldObject("carton", "box", 0.12, 0.08, 0.15, 0.0, x_left_edge + 0.06, 0.0)
    assert measure_object(picker_camera.render(obj.shapes(1.0)), config).code == OUT_OF_FRAME
