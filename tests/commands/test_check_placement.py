"""`smartpack check-placement AFTER.db3 --before BEFORE.db3 ...` on recordings the simulator wrote."""

import json
import math

import pytest

from smartpack.cli import main
from smartpack.recording import write_recording
from smartpack.sim.d435 import SimulatedD435
from smartpack.sim.world import PlacedBox, World
from smartpack.station import StationConfig

KEYS = ["found", "ok", "x_mm", "y_mm", "yaw_deg", "top_mm", "offset_mm", "yaw_error_deg", "reason"]
SIZE = (0.6, 0.4, 0.3)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """before.db3 (one item in the crate), after.db3 (a 190 x 110 x 60 mm tray put at x 300, y 200 mm, yaw 2 deg,
    two frames) and picker.db3 (a picker camera's frame)."""
    d = tmp_path_factory.mktemp("check")
    cc = StationConfig().container_camera
    camera = SimulatedD435(cc.intrinsics.to_intrinsics(), cc.T, rng=11, serial="SIMCONTAINER")
    world = World(SIZE, [PlacedBox(0.2, 0.13, 0.025, 0.105, 0.07, 0.0)])
    before = write_recording(d / "before.db3", [camera.render(world.shapes())])
    world.add(PlacedBox(0.19, 0.11, 0.06, 0.3, 0.2, 0.0, math.radians(2.0)))
    after = write_recording(d / "after.db3", [camera.render(world.shapes()) for _ in range(2)])
    picker = SimulatedD435(cc.intrinsics.to_intrinsics(), cc.T, rng=1, serial="SIMPICKER")
    pick = write_recording(d / "picker.db3", [picker.render(world.shapes())])
    return before, after, pick


def run(capsys, *args):
    code = main(["check-placement", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_contract_placed_as_proposed(recordings, capsys):
    before, after, _ = recordings
    code, out, err = run(capsys, after, "--before", before, "--item", "190x110x60", "--planned", "299,201,0", "--json")
    assert code == 0, err
    obs = json.loads(out)
    assert list(obs) == KEYS
    assert obs["found"] and obs["ok"] and obs["reason"] == "placed as proposed"
    assert abs(obs["x_mm"] - 300) < 3 and abs(obs["y_mm"] - 200) < 3 and abs(obs["yaw_deg"] - 2) < 1.5
    assert abs(obs["top_mm"] - 60) < 3 and abs(obs["offset_mm"] - math.hypot(1, 1)) < 3


def test_a_misplaced_item_exits_0_with_the_reason(recordings, capsys):
    before, after, _ = recordings
    code, out, _ = run(capsys, after, "--before", before, "--item", "190x110x60", "--planned", "340,200,90")
    assert code == 0
    first = out.splitlines()[0]
    assert first.startswith("placed 4") and "mm to the left, turned 88 degrees" in first, out
    assert out.splitlines()[1].startswith("seen: x 30")


def test_nothing_new_between_two_frames_of_one_recording(recordings, capsys):
    _, after, _ = recordings
    code, out, _ = run(capsys, after, "--before", after, "--before-frame", "0", "--item", "190x110x60",
                       "--planned", "300,200,0", "--json")
    assert code == 0
    obs = json.loads(out)
    assert obs == {"found": False, "ok": False, "x_mm": None, "y_mm": None, "yaw_deg": None, "top_mm": None,
                   "offset_mm": None, "yaw_error_deg": None, "reason": "not found: nothing new in the container"}


@pytest.mark.parametrize(("args", "message"), [
    (["{tmp}/nope.db3", "--before", "{before}"], "nope.db3: no such file"),
    (["{pick}", "--before", "{before}"], "holds the picker camera's frames (serial SIMPICKER)"),
    (["{after}", "--before", "{pick}"], "holds the picker camera's frames (serial SIMPICKER)"),
    (["{after}", "--before", "{before}", "--item", "190x110"], "--item expects WxHxD, got '190x110'"),
    (["{after}", "--before", "{before}", "--item", "190xabcx60"], "--item expects WxHxD as numbers"),
    (["{after}", "--before", "{before}", "--item", "190x-110x60"], "--item expects positive sizes in mm"),
    (["{after}", "--before", "{before}", "--item", "nanx110x60"], "--item expects finite numbers"),
    (["{after}", "--before", "{before}", "--item", "700x110x60"], "does not fit the 600 x 400 x 300 mm container"),
    (["{after}", "--before", "{before}", "--planned", "300;200;0"], "--planned expects X,Y,YAW, got '300;200;0'"),
    (["{after}", "--before", "{before}", "--planned", "900,200,0"], "is outside the 600 x 400 mm container"),
    (["{after}", "--before", "{after}"], "the same frame for before and after"),
    (["{after}", "--before", "{before}", "--before-frame", "3"], "frame 3 asked for, the recording holds 1"),
    (["{after}", "--before", "{tmp}/station.toml"], "expected a RealSense recording (.db3 or .bag)"),
])
def test_bad_input_is_one_line_and_exit_2(recordings, tmp_path, capsys, args, message):
    before, after, pick = recordings
    (tmp_path / "station.toml").write_text(StationConfig().to_toml())
    fmt = {"tmp": tmp_path, "before": before, "after": after, "pick": pick}
    args = [a.format(**fmt) for a in args]
    defaults = {"--item": "190x110x60", "--planned": "300,200,0"}
    for flag, value in defaults.items():
        if flag not in args:
            args += [flag, value]
    code, out, err = run(capsys, *args)
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("smartpack check-placement: error: ") and message in lines[0], err


def test_simulate_takes_a_share_of_gross_errors(capsys):
    args = ["simulate", "--containers", "1", "--sensing", "ideal", "--seed", "3", "--json", "--quiet"]
    assert main(args) == 0
    plain = json.loads(capsys.readouterr().out)["containers"][0]
    assert main([*args, "--gross-error-share", "0"]) == 0
    assert json.loads(capsys.readouterr().out)["containers"][0]["items_placed"] == plain["items_placed"]
    assert main([*args, "--gross-error-share", "0.5"]) == 0
    assert json.loads(capsys.readouterr().out)["containers"][0]["occupancy"] != plain["occupancy"]
    assert main([*args, "--gross-error-share", "1.5"]) == 2
    assert "--gross-error-share expects a share from 0 to 1" in capsys.readouterr().err
