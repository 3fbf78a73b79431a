"""`smartpack measure RECORDING --json`, run as a user would."""

import json
from pathlib import Path

import numpy as np
import pytest

from smartpack.geometry import DepthFrame, make_T
from smartpack.recording import write_recording
from smartpack.sim.picker import random_held_object
from smartpack.sim.scene import Box
from smartpack.station import StationConfig
from tests.helpers import FRAME_KEYS, smartpack


@pytest.fixture()
def recording(tmp_path, picker_camera):
    obj = random_held_object("coffee 4-pack tray", np.random.default_rng(2))
    held = [picker_camera.render(obj.shapes(1.0)) for _ in range(3)]
    empty = picker_camera.render([Box((6, 4, 0.05), make_T(np.eye(3), [0, 0, 2.5]))])
    f0 = held[0]
    zeros = DepthFrame(np.zeros_like(f0.depth_raw), f0.intrinsics, f0.depth_scale_m, 1.0, f0.serial, 99)
    path = write_recording(tmp_path / "picker.db3", [*held, empty, zeros])
    return path, obj


def test_measure_json_contract(recording):
    path, obj = recording
    out = smartpack("measure", str(path), "--json")
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert set(doc) == {"frames", "summary"}
    frames = doc["frames"]
    assert [list(f) for f in frames] == [FRAME_KEYS] * 5
    assert [f["code"] for f in frames] == [0, 0, 0, -2, -1]
    truth = obj.truth(np.radians(frames[0]["phi_deg"]))
    for f in frames[:3]:
        assert abs(f["w_mm"] - truth["w_m"] * 1000) < 1.5
        assert abs(f["h_mm"] - truth["h_m"] * 1000) < 1.5
        assert abs(f["d_mm"] - truth["d_m"] * 1000) < 1.0
        assert f["time_ms"] > 0
    for f in frames[3:]:
        assert all(f[k] is None for k in FRAME_KEYS if k not in ("frame", "code", "time_ms"))
    assert doc["summary"]["frames"] == 5 and doc["summary"]["measured"] == 3
    assert doc["summary"]["fused"]["code"] == 0
    assert out.stderr == ""  # one object: no warning


def test_a_recording_damaged_mid_file_is_a_warning(recording):
    """The player ends at the first depth frame it cannot decode: the frames before it are measured,
    and the user is told the file held more."""
    import sqlite3

    path, _ = recording
    with sqlite3.connect(path) as db:
        (third,) = db.execute("select m.id from messages m join topics t on m.topic_id = t.id where t.name like "
                              "'%/Depth_%/image/data%' order by m.timestamp limit 1 offset 2").fetchone()
        db.execute("update messages set data = substr(data, 1, 100) where id = ?", (third,))
    db.close()
    out = smartpack("measure", str(path), "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["summary"]["frames"] == 2
    assert out.stderr == (f"smartpack measure: warning: {path}: read 2 of its 5 recorded depth frames; the rest "
                          "could not be decoded (the file is damaged there)\n")


def test_fusing_frames_of_several_objects_is_a_warning():
    """A session's picker.db3 holds every item of the session; its fused measurement, a median over
    a milk carton and a cheese tray, came with no word that it means nothing."""
    sample = Path(__file__).resolve().parents[2] / "recordings" / "sample" / "picker.db3"
    out = smartpack("measure", str(sample), "--json")
    assert out.returncode == 0 and json.loads(out.stdout)["summary"]["fused"]["code"] == 0
    assert out.stderr.startswith("smartpack measure: warning: the frames' sizes differ by up to ")
    assert out.stderr.count("\n") == 1


def test_measure_table_output(recording):
    out = smartpack("measure", str(recording[0]))
    assert out.returncode == 0
    assert "3 of 5 frames measured" in out.stdout


@pytest.mark.parametrize("args", [["nope.db3"], ["--config", "missing.toml", "x.db3"], ["station.toml"]])
def test_bad_input_is_one_line_and_non_zero(args, tmp_path):
    out = smartpack("measure", *args, "--json")
    assert out.returncode == 2
    assert out.stdout == ""
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert out.stderr.startswith("smartpack measure: error:")


def test_bad_config_file_names_the_key(tmp_path, recording):
    cfg = tmp_path / "station.toml"
    cfg.write_text(StationConfig().to_toml().replace("d_obj_m = 0.3", "d_obj_m = -1"))
    out = smartpack("measure", str(recording[0]), "--config", str(cfg), "--json")
    assert out.returncode == 2 and "picker.d_obj_m must be positive" in out.stderr
