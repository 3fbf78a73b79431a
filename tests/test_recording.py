"""RealSense recordings: written through rs.recorder, read back through rs.pipeline."""

import sqlite3

import numpy as np
import pytest

from smartpack.geometry import DepthFrame
from smartpack.recording import DepthRecorder, write_recording
from smartpack.sim.picker import random_held_object
from smartpack.sources.playback import RecordingError, read_depth_frames


@pytest.fixture()
def frames(picker_camera, config):
    rng = np.random.default_rng(4)
    return [picker_camera.render(random_held_object("6-can multipack", rng).shapes(1.0)) for _ in range(3)]


def test_round_trip_keeps_frames_and_intrinsics(tmp_path, frames):
    path = write_recording(tmp_path / "picker.db3", frames)
    back = list(read_depth_frames(path))
    assert len(back) == len(frames)
    for a, b in zip(frames, back, strict=True):
        assert np.array_equal(a.depth_raw, b.depth_raw)
        assert a.intrinsics == b.intrinsics
        assert a.depth_scale_m == b.depth_scale_m
        assert b.serial == "SIMPICKER01"
        assert b.frame_number == a.frame_number
        assert b.timestamp_s == pytest.approx(a.timestamp_s, abs=1e-6)


def test_recorder_refuses_a_frame_of_another_camera(tmp_path, frames):
    f = frames[0]
    other = DepthFrame(f.depth_raw, f.intrinsics, f.depth_scale_m, serial="OTHER")
    with DepthRecorder(tmp_path / "p.db3", f.intrinsics, f.depth_scale_m, f.serial) as rec:
        rec.write(f)
        with pytest.raises(ValueError, match="another camera"):
            rec.write(other)
    assert len(list(read_depth_frames(tmp_path / "p.db3"))) == 1


def test_recorder_writes_db3_only(tmp_path, frames):
    with pytest.raises(ValueError, match=r"\.db3"):
        write_recording(tmp_path / "p.bag", frames)


def _color_only_recording(path):
    import pyrealsense2 as rs

    dev = rs.software_device()
    sensor = dev.add_sensor("RGB Camera")
    intr = rs.intrinsics()
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = 64, 48, 50, 50, 32, 24
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid, vs.width, vs.height, vs.fps, vs.bpp = rs.stream.color, 0, 1, 64, 48, 30, 3
    vs.fmt, vs.intrinsics = rs.format.rgb8, intr
    profile = sensor.add_video_stream(vs).as_video_stream_profile()
    rec = rs.recorder(str(path), dev)
    q = rs.frame_queue(2)
    sensor.open(profile)
    sensor.start(q)
    f = rs.software_video_frame()
    f.pixels, f.bpp, f.stride, f.timestamp = np.zeros((48, 64, 3), np.uint8), 3, 192, 0.0
    f.domain, f.frame_number, f.profile = rs.timestamp_domain.hardware_clock, 1, profile
    sensor.on_video_frame(f)
    q.wait_for_frame(1000)
    sensor.stop()
    sensor.close()
    del rec


def _bad_file(kind: str, tmp_path, frames):
    path = tmp_path / f"{kind}.db3"
    if kind == "missing":
        return path
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        good = write_recording(tmp_path / "good.db3", frames)
        path.write_bytes(good.read_bytes()[: good.stat().st_size // 3])
    elif kind == "garbage":
        path.write_bytes(np.random.default_rng(0).bytes(5000))
    elif kind == "foreign_sqlite":
        with sqlite3.connect(path) as db:
            db.execute("create table t (x)")
    elif kind == "no_depth":
        _color_only_recording(path)
    elif kind == "old_bag_text":
        path = tmp_path / "notes.bag"
        path.write_text("not a bag\n")
    elif kind == "wrong_suffix":
        path = tmp_path / "frames.npy"
        path.write_bytes(b"\x93NUMPY")
    return path


@pytest.mark.parametrize(
    ("kind", "match"),
    [
        ("missing", "no such file"),
        ("empty", "empty file"),
        ("truncated", "not a readable RealSense recording.*malformed"),
        ("garbage", "not a readable RealSense recording.*not a database"),
        ("foreign_sqlite", "not a readable RealSense recording"),
        ("no_depth", "no depth stream"),
        ("old_bag_text", "not a readable RealSense recording"),
        ("wrong_suffix", r"expected a RealSense recording \(.db3 or .bag\)"),
    ],
)
def test_bad_recordings_get_one_line_errors(kind, match, tmp_path, frames):
    path = _bad_file(kind, tmp_path, frames)
    with pytest.raises(RecordingError, match=match) as info:
        list(read_depth_frames(path))
    assert "\n" not in str(info.value)
