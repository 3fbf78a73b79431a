"""The older RealSense .bag (ROS1) format that RealSense Viewer users hold: read like a .db3."""

import json

import numpy as np

from smartpack.sim.picker import random_held_object
from smartpack.sources.playback import read_depth_frames
from tests.helpers import FRAME_KEYS, smartpack
from tests.ros1_bag import write_ros1_bag


def test_bag_frames_read_back_identically(tmp_path, picker_camera, config):
    rng = np.random.default_rng(8)
    frames = [picker_camera.render(random_held_object("6-can multipack", rng).shapes(1.0)) for _ in range(3)]
    path = write_ros1_bag(tmp_path / "picker.bag", frames)
    back = list(read_depth_frames(path))
    assert len(back) == 3
    for a, b in zip(frames, back, strict=True):
        assert np.array_equal(a.depth_raw, b.depth_raw)
        assert a.intrinsics == b.intrinsics and b.serial == a.serial
        assert b.depth_scale_m == a.depth_scale_m


def test_measure_a_bag(tmp_path, picker_camera, config):
    obj = random_held_object("coffee 4-pack tray", np.random.default_rng(1))
    path = write_ros1_bag(tmp_path / "picker.bag", [picker_camera.render(obj.shapes(1.0)) for _ in range(2)])
    out = smartpack("measure", str(path), "--json")
    assert out.returncode == 0, out.stderr
    frames = json.loads(out.stdout)["frames"]
    assert [list(f) for f in frames] == [FRAME_KEYS] * 2 and [f["code"] for f in frames] == [0, 0]
    truth = obj.truth(np.radians(frames[0]["phi_deg"]))
    assert abs(frames[0]["w_mm"] - truth["w_m"] * 1000) < 1.5
