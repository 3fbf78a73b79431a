"""Station calibration against the D435 simulator: container pose and size, picker Z and edge bias, bad input."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import numpy as np
import pytest

from smartpack import cli
from smartpack.calibration import calibrate_container, calibrate_picker, parse_reference
from smartpack.geometry import invert_T, make_T, rot_x, rot_y, rot_z
from smartpack.heightmap import build_heightmap
from smartpack.measure import measure_object
from smartpack.planning import Item, get_planner
from smartpack.recording import write_recording
from smartpack.sim.d435 import D435Model, SimulatedD435
from smartpack.sim.picker import HeldObject
from smartpack.sim.scene import Box
from smartpack.sim.world import PlacedBox, World, crate_shapes
from smartpack.station import StationConfig, load_config

NOMINAL = (0.600, 0.400, 0.300)


def look_at(position, target, roll_rad: float = 0.0) -> np.ndarray:
    """T_container_camera of a camera at ``position`` looking at ``target``, image x near container +x."""
    p, t = np.asarray(position, float), np.asarray(target, float)
    f = (t - p) / np.linalg.norm(t - p)
    down = np.cross(f, [1.0, 0.0, 0.0])  # image y: container -y for a camera looking down
    down /= np.linalg.norm(down)
    right = np.cross(down, f)
    return make_T(np.column_stack([right, down, f]) @ rot_z(roll_rad), p)


def random_station(seed: int):
    """A crate of perturbed size and a camera at a random tilt (<= 20 deg), height and offset."""
    rng = np.random.default_rng(seed)
    size = tuple(float(v) for v in np.array(NOMINAL) + rng.uniform(-0.015, 0.015, 3))
    tilt = math.radians(rng.uniform(0.0, 20.0))
    azimuth = rng.uniform(-math.pi, math.pi)
    height = rng.uniform(0.9, 1.3)
    target = np.array([size[0] / 2, size[1] / 2, 0.0]) + np.append(rng.uniform(-0.03, 0.03, 2), 0.0)
    position = target + height * np.array([math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth),
                                           math.cos(tilt)])
    T = look_at(position, target, rng.uniform(-0.1, 0.1))
    return size, T, rng


def with_container(config: StationConfig, T: np.ndarray, size=None) -> StationConfig:
    cam = dataclasses.replace(config.container_camera, T_container_camera=tuple(map(tuple, np.asarray(T).tolist())))
    container = dataclasses.replace(config.container, inner_size_m=tuple(size or config.container.inner_size_m))
    return dataclasses.replace(config, container_camera=cam, container=container)


def perturbed(T: np.ndarray, rng: np.random.Generator, angle_deg: float = 4.0, offset_m: float = 0.05) -> np.ndarray:
    """``T`` moved by up to ``offset_m`` and turned by up to ``angle_deg``: what an installer would guess."""
    a = np.radians(rng.uniform(-angle_deg, angle_deg, 3))
    dR = rot_x(a[0]) @ rot_y(a[1]) @ rot_z(a[2])
    return make_T(dR @ T[:3, :3], T[:3, 3] + rng.uniform(-offset_m, offset_m, 3))


def render_container(T: np.ndarray, shapes, config: StationConfig, seed: int = 0, model: D435Model | None = None):
    K = config.container_camera.intrinsics.to_intrinsics()
    return SimulatedD435(K, T, model=model, rng=seed, serial="SIMCONT01").render(shapes)


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(rotation error in degrees, translation error in metres) of T_container_camera."""
    dR = T_est[:3, :3] @ T_true[:3, :3].T
    angle = math.degrees(math.acos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0)))
    return angle, float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))


def half_turn(T: np.ndarray, size) -> np.ndarray:
    """T_container_camera of the same camera in the frame at the opposite floor corner."""
    L, W, _ = size
    return make_T(rot_z(math.pi), np.array([L, W, 0.0])) @ T


# --- Container camera ---------------------------------------------------------------------------

@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
def test_container_pose_and_size_recovered(config, seed):
    size, T_true, rng = random_station(seed)
    guess = with_container(config, perturbed(T_true, rng))  # nominal inner size, roughly known pose
    frame = render_container(T_true, crate_shapes(size), config, seed=seed)
    cal = calibrate_container(frame, guess)
    assert cal, cal.reason
    angle_deg, offset_m = pose_error(cal.T_container_camera, T_true)
    assert angle_deg < 0.2
    assert offset_m < 0.002
    assert np.max(np.abs(np.array(cal.inner_size_m) - size)) < 0.002
    assert cal.floor_rms_m < 2 * cal.expected_rms_m
    assert {w.side for w in cal.walls} == {"x=0", "x=L", "y=0", "y=W"}
    assert all(w.rms_m < 0.003 for w in cal.walls)


def test_nominal_config_straight_down_camera_tilted(config):
    """The built-in (straight-down) pose as the only prior; the real camera leans 15 deg and sits off centre."""
    size = (0.610, 0.395, 0.305)
    T_true = look_at((0.36, 0.02, 1.05), (0.31, 0.21, 0.0))
    assert math.degrees(math.acos(-T_true[2, 2])) > 10
    cal = calibrate_container(render_container(T_true, crate_shapes(size), config, seed=11), config)
    assert cal, cal.reason
    angle_deg, offset_m = pose_error(cal.T_container_camera, T_true)
    assert angle_deg < 0.2 and offset_m < 0.002
    assert np.max(np.abs(np.array(cal.inner_size_m) - size)) < 0.002


@pytest.mark.parametrize("seed", [3, 8])
def test_crate_standing_on_a_larger_floor(config, seed):
    """The ground around the crate (50 mm below its floor, on feet) is a larger plane than the crate's floor."""
    size, T_true, _ = random_station(seed)
    ground = Box((4.0, 4.0, 0.02), make_T(np.eye(3), np.array([0.3, 0.2, -0.06])))
    frame = render_container(T_true, crate_shapes(size) + [ground], config, seed=seed)
    cal = calibrate_container(frame, config)  # the built-in pose as the prior
    assert cal, cal.reason
    angle_deg, offset_m = pose_error(cal.T_container_camera, T_true)
    assert angle_deg < 0.2 and offset_m < 0.002
    assert np.max(np.abs(np.array(cal.inner_size_m) - size)) < 0.002


def test_corner_nearest_the_configured_origin(config):
    """Of the two valid corners, the one nearest the configured frame's origin becomes the origin."""
    size, T_true, rng = random_station(7)
    frame = render_container(T_true, crate_shapes(size), config, seed=7)
    T_flipped = half_turn(T_true, size)
    cal = calibrate_container(frame, with_container(config, perturbed(T_flipped, rng)))
    assert cal, cal.reason
    angle_deg, offset_m = pose_error(cal.T_container_camera, T_flipped)
    assert angle_deg < 0.2 and offset_m < 0.002
    assert "configured origin" in cal.corner_note


def test_heightmap_and_plan_after_calibration_match_the_true_configuration(config):
    size, T_true, rng = random_station(8)
    guess = with_container(config, perturbed(T_true, rng))
    cal = calibrate_container(render_container(T_true, crate_shapes(size), config, seed=8), guess)
    assert cal, cal.reason
    calibrated = cal.apply(guess)
    truth = with_container(config, T_true, size)
    world = World(size, [PlacedBox(0.20, 0.15, 0.12, 0.11, 0.085, 0.0), PlacedBox(0.15, 0.12, 0.20, 0.30, 0.07, 0.0)])
    frame = render_container(T_true, world.shapes(), config, seed=9)
    hm_cal, hm_true, hm_guess = (build_heightmap(frame, c) for c in (calibrated, truth, guess))
    assert hm_cal.shape == hm_true.shape
    diff = np.abs(hm_cal.heights_m - hm_true.heights_m)
    assert np.median(diff) < 0.0005 and np.percentile(diff, 99) < 0.005
    # The uncalibrated guess is visibly wrong where the calibrated one is right.
    assert np.percentile(np.abs(hm_guess.heights_m[: hm_true.shape[0], : hm_true.shape[1]]
                                - hm_true.heights_m[: hm_guess.shape[0], : hm_guess.shape[1]]), 99) > 0.02
    plan = get_planner("smart")
    item = Item(0.18, 0.12, 0.10)
    p_cal, p_true = plan(hm_cal, item, calibrated.planning), plan(hm_true, item, truth.planning)
    assert p_cal and p_true
    assert abs(p_cal.x_m - p_true.x_m) <= 0.004 and abs(p_cal.y_m - p_true.y_m) <= 0.004
    assert math.isclose(p_cal.yaw_rad, p_true.yaw_rad, abs_tol=1e-6)
    assert abs(p_cal.h_thres_m - p_true.h_thres_m) < 0.011


def _ground():
    return [Box((4.0, 4.0, 0.02), make_T(np.eye(3), np.array([0.3, 0.2, -0.01])))]


def _full(size):
    L, W, _ = size
    boxes = [PlacedBox(L / 2, W / 2, h, (i + 0.5) * L / 2, (j + 0.5) * W / 2, 0.0)
             for (i, j), h in zip([(0, 0), (1, 0), (0, 1), (1, 1)], (0.25, 0.20, 0.28, 0.22))]
    return World(size, boxes).shapes()


def _one_item(size):
    return World(size, [PlacedBox(0.25, 0.18, 0.15, 0.30, 0.20, 0.0)]).shapes()


@pytest.mark.parametrize(("scene", "camera", "match"), [
    ("ground", "default", "walls not found"),
    ("full", "default", "too few floor points|not empty|inner size"),
    ("one item", "default", "not empty"),
    ("crate", "at a wall", "no floor|too few floor points|walls not found"),
    ("small crate", "default", "inner size .* is far from the configured"),
    ("nothing", "default", "valid depth pixels|no floor"),
], ids=["no-container", "full", "one-item", "wrong-view", "wrong-container", "nothing"])
def test_bad_container_capture_is_refused(config, scene, camera, match):
    shapes = {
        "ground": _ground(), "full": _full(NOMINAL), "one item": _one_item(NOMINAL),
        "crate": crate_shapes(NOMINAL), "small crate": crate_shapes((0.40, 0.30, 0.20)),
        "nothing": [Box((0.01, 0.01, 0.01), make_T(np.eye(3), np.array([5.0, 5.0, 5.0])))],
    }[scene]
    T = config.container_camera.T
    if camera == "at a wall":  # beside the crate at rim height, looking sideways at its outer wall
        T = look_at((0.3, -0.9, 0.15), (0.3, 0.2, 0.15))
    cal = calibrate_container(render_container(T, shapes, config, seed=3), config)
    assert not cal
    assert cal.reason and "\n" not in cal.reason
    assert re.search(match, cal.reason), cal.reason
    with pytest.raises(ValueError, match="nothing to apply"):
        cal.apply(config)


# --- Picker -------------------------------------------------------------------------------------

REFERENCE = (0.100, 0.100, 0.100)


def picker_frames(config, z_picker_m: float, model: D435Model, n: int, seed: int, size=REFERENCE, kind="box"):
    K = config.picker_camera.intrinsics.to_intrinsics()
    cam = SimulatedD435(K, np.eye(4), model=model, rng=seed, serial="SIMPICK01")
    rng = np.random.default_rng(seed)
    objects = [HeldObject("ref", kind, *size, rng.uniform(-1.5, 1.5), *rng.uniform(-0.02, 0.02, 2)) for _ in range(n)]
    return [cam.render(o.shapes(z_picker_m)) for o in objects], objects


@pytest.mark.parametrize(("z_true", "fattening"), [(1.05, 0.9), (0.96, 0.5), (1.00, 0.1), (1.25, 0.5)])
def test_picker_calibration_recovers_z_and_removes_the_edge_bias(config, z_true, fattening):
    """1.25 m: the box hangs below the configured depth band (Z_picker 1.0 m, D_obj 0.3 m) and is searched for."""
    model = D435Model(fattening_prob=fattening)
    frames, _ = picker_frames(config, z_true, model, n=4, seed=int(z_true * 100))
    cal = calibrate_picker(frames, config, REFERENCE)
    assert cal, cal.reason
    assert abs(cal.z_picker_m - z_true) < 0.001
    calibrated = cal.apply(config)
    truth_z = dataclasses.replace(config, picker=dataclasses.replace(config.picker, z_picker_m=z_true))
    # Other objects, measured with the calibrated station and with the true Z but the default bias.
    test_frames, objects = picker_frames(config, z_true, model, n=4, seed=77, size=(0.200, 0.134, 0.122))
    err_cal, err_default, d_err = [], [], []
    for frame, obj in zip(test_frames, objects):
        truth = obj.truth()
        m_cal, m_def = measure_object(frame, calibrated), measure_object(frame, truth_z)
        assert m_cal and m_def
        err_cal += [m_cal.w_m - truth["w_m"], m_cal.h_m - truth["h_m"]]
        err_default += [m_def.w_m - truth["w_m"], m_def.h_m - truth["h_m"]]
        d_err.append(abs(m_cal.d_m - truth["d_m"]) - abs(m_def.d_m - truth["d_m"]))
    assert abs(np.mean(err_cal)) < 0.0004
    if abs(fattening - 0.5) > 0.2:  # the default (0.5 px) is wrong for this sensor: calibration fixes it
        assert abs(np.mean(err_default)) > 0.0006
        assert abs(np.mean(err_cal)) < abs(np.mean(err_default)) / 2
    assert max(d_err) < 0.001  # d as good as with the true Z_picker


@pytest.mark.parametrize(("what", "match"), [
    ("no box", "does not match the reference|not found"),
    ("wrong size", "does not match the reference"),
    ("round", "round|does not match"),
    ("nothing", "not found"),
])
def test_bad_picker_capture_is_refused(config, what, match):
    model = D435Model()
    if what == "no box":  # the picker alone
        K = config.picker_camera.intrinsics.to_intrinsics()
        obj = HeldObject("ref", "box", *REFERENCE, 0.0, 0.0, 0.0)
        frames = [SimulatedD435(K, np.eye(4), rng=1).render(obj.shapes(1.0)[1:])]
    elif what == "wrong size":
        frames, _ = picker_frames(config, 1.0, model, 2, 3, size=(0.15, 0.10, 0.10))
    elif what == "round":
        frames, _ = picker_frames(config, 1.0, model, 2, 3, kind="cylinder")
    else:
        K = config.picker_camera.intrinsics.to_intrinsics()
        frames = [SimulatedD435(K, np.eye(4), rng=1).render([Box((0.01,) * 3, make_T(np.eye(3), [3.0, 3.0, 9.0]))])]
    cal = calibrate_picker(frames, config, REFERENCE)
    assert not cal
    assert re.search(match, cal.reason), cal.reason
    with pytest.raises(ValueError, match="nothing to apply"):
        cal.apply(config)


@pytest.mark.parametrize("text", ["100x100", "axbxc", "100x-1x100", ""])
def test_reference_parse_errors(text):
    with pytest.raises(ValueError, match="expected WxHxD in mm"):
        parse_reference(text)


# --- CLI on real RealSense recordings -------------------------------------------------------------

@pytest.fixture()
def station_toml(tmp_path, config):
    path = tmp_path / "station.toml"
    config.save(path)
    return path


def test_cli_container_writes_the_config_with_a_backup(tmp_path, config, station_toml, capsys):
    size = (0.605, 0.398, 0.302)
    T_true = look_at((0.34, 0.12, 1.08), (0.30, 0.21, 0.0), 0.02)
    frames = [render_container(T_true, crate_shapes(size), config, seed=s) for s in (1, 2, 3)]
    rec = write_recording(tmp_path / "container.db3", frames)
    before = station_toml.read_text()
    rc = cli.main(["calibrate", "container", str(rec), "--config", str(station_toml), "--write", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out
    assert out["ok"] and out["written"] == str(station_toml)
    T = np.array(out["T_container_camera"])
    assert T.shape == (4, 4)
    angle_deg, offset_m = pose_error(T, T_true)
    assert angle_deg < 0.2 and offset_m < 0.002
    assert np.allclose(out["inner_size_mm"], np.array(size) * 1000, atol=2.0)
    assert {"floor_rms_mm", "walls", "corner_error_deg"} <= set(out["residuals"])
    backups = list(tmp_path.glob("station.toml.bak-*"))
    assert len(backups) == 1 and backups[0].read_text() == before
    written = load_config(station_toml)
    assert np.allclose(written.container_camera.T, T, atol=1e-5)
    assert np.allclose(written.container.inner_size_m, np.array(size), atol=0.002)
    assert written.picker == config.picker and written.planning == config.planning


def test_cli_picker_writes_z_and_bias(tmp_path, config, station_toml, capsys):
    frames, _ = picker_frames(config, 1.03, D435Model(fattening_prob=0.8), n=3, seed=5)
    rec = write_recording(tmp_path / "picker.db3", frames)
    rc = cli.main(["calibrate", "picker", str(rec), "--reference", "100x100x100", "--config", str(station_toml),
                   "--write", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0, out
    assert abs(out["z_picker_mm"] - 1030.0) < 1.0
    assert out["edge_bias_px"] > 0.6 and out["edge_bias_mm"] > 0
    written = load_config(station_toml)
    assert abs(written.picker.z_picker_m - 1.03) < 0.001
    assert written.picker.edge_bias_px == pytest.approx(out["edge_bias_px"], abs=1e-3)
    assert written.container_camera == config.container_camera


@pytest.mark.parametrize("case", ["no-container", "no-reference", "live-no-camera"])
def test_cli_refusal_leaves_the_config_untouched(tmp_path, config, station_toml, capsys, case):
    if case == "no-container":
        rec = write_recording(tmp_path / "c.db3", [render_container(config.container_camera.T, _ground(), config)])
        argv = ["calibrate", "container", str(rec)]
    elif case == "no-reference":
        K = config.picker_camera.intrinsics.to_intrinsics()
        obj = HeldObject("ref", "box", *REFERENCE, 0.0, 0.0, 0.0)
        rec = write_recording(tmp_path / "p.db3", [SimulatedD435(K, np.eye(4), rng=2).render(obj.shapes(1.0)[1:])])
        argv = ["calibrate", "picker", str(rec), "--reference", "100x100x100"]
    else:
        argv = ["calibrate", "container", "--live"]
    before = station_toml.read_bytes()
    rc = cli.main(argv + ["--config", str(station_toml), "--write"])
    err = capsys.readouterr().err
    assert rc == 1
    assert len(err.strip().splitlines()) == 1, err
    if case == "live-no-camera":
        assert "no RealSense camera connected" in err
    assert station_toml.read_bytes() == before
    assert not list(tmp_path.glob("station.toml.bak-*"))


def test_cli_bad_arguments(tmp_path, station_toml, capsys):
    assert cli.main(["calibrate", "container", str(tmp_path / "missing.db3")]) == 2
    assert cli.main(["calibrate", "picker", str(tmp_path / "missing.db3"), "--reference", "100x100"]) == 2
    assert "expected WxHxD" in capsys.readouterr().err
    rec = tmp_path / "x.db3"
    rec.write_bytes(b"x")
    assert cli.main(["calibrate", "container", str(rec), "--write"]) == 2
    assert "--write needs --config" in capsys.readouterr().err


def test_half_turn_helper_is_a_container_frame_change():
    T = look_at((0.3, 0.1, 1.0), (0.3, 0.2, 0.0))
    flipped = half_turn(T, NOMINAL)
    assert np.allclose(half_turn(flipped, NOMINAL), T)
    assert np.allclose(invert_T(flipped)[:3, :3] @ [0, 0, 1], invert_T(T)[:3, :3] @ [0, 0, 1])
