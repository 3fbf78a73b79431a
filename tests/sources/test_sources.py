"""Frame sources on recordings: cameras selected by serial through the live code path, and their failures."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest

from smartpack.geometry import DepthFrame
from smartpack.realsense_sdk import rs
from smartpack.recording import write_recording
from smartpack.sources.base import EndOfRecording, FrameSource, SourceError
from smartpack.sources.playback import PlaybackSource, RecordingError
from smartpack.sources.player import wait_until_stopped
from smartpack.sources.realsense import CameraUnavailable, RealSenseSource, RsCamera, list_devices
from smartpack.station import StationConfig
from tests.helpers import smartpack


def frames(serial: str, n: int, base: int, config) -> list[DepthFrame]:
    intr = config.picker_camera.intrinsics.to_intrinsics()
    rng = np.random.default_rng(base)
    return [
        DepthFrame(rng.integers(base, base + 50, (intr.height, intr.width)).astype(np.uint16), intr, 0.001,
                   timestamp_s=10.0 + i / 30, serial=serial, frame_number=i + 1)
        for i in range(n)
    ]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    config = StationConfig()
    d = tmp_path_factory.mktemp("rec")
    pick, cont = frames("812612345678", 3, 700, config), frames("812687654321", 2, 400, config)
    return write_recording(d / "picker.db3", pick), write_recording(d / "container.db3", cont), pick, cont


def with_serials(config, picker: str, container: str) -> StationConfig:
    return dataclasses.replace(
        config,
        picker_camera=dataclasses.replace(config.picker_camera, serial=picker),
        container_camera=dataclasses.replace(config.container_camera, serial=container),
    )


def test_playback_selects_cameras_by_serial_and_ends_cleanly(recordings, config):
    p, c, pick, cont = recordings
    cfg = with_serials(config, "812612345678", "812687654321")
    src = PlaybackSource(cfg, p, c)
    assert isinstance(src, FrameSource) and src.name == "playback"
    got = [src.picker_frame() for _ in pick]
    assert np.array_equal(src.container_frame().depth_raw, cont[0].depth_raw)
    for a, b in zip(pick, got, strict=True):
        assert np.array_equal(a.depth_raw, b.depth_raw)
        assert b.serial == a.serial and b.intrinsics == a.intrinsics and b.frame_number == a.frame_number
        assert b.timestamp_s == pytest.approx(a.timestamp_s, abs=1e-6)
    with pytest.raises(EndOfRecording, match="picker recording .*end of recording after 3 frames") as info:
        src.picker_frame()
    assert info.value.frames == 3
    assert np.array_equal(src.container_frame().depth_raw, cont[1].depth_raw)
    src.close()
    src.close()


def test_recording_of_another_camera_than_configured(recordings, config, tmp_path):
    p, c, *_ = recordings
    with pytest.raises(RecordingError, match=r"recorded camera 812612345678 is not the picker camera .*= 999"):
        PlaybackSource(with_serials(config, "999", ""), p, c)
    with pytest.raises(RecordingError, match="the same recording for both cameras"):
        PlaybackSource(config, p, p)
    copy = tmp_path / "copy.db3"
    copy.write_bytes(p.read_bytes())
    with pytest.raises(RecordingError, match="both hold camera 812612345678"):
        PlaybackSource(config, p, copy)


def test_swapped_recordings_are_refused(recordings, config, tmp_path):
    """Swapped by hand, the two files played back nonsense (picker frames planned as the container's):
    a file that holds the other camera's serial is refused, whether that serial is configured or the
    simulator's."""
    p, c, *_ = recordings
    with pytest.raises(RecordingError, match=r"container.db3: holds the container camera's frames "
                                             r"\(serial 812687654321\), not the picker camera's: .*swapped"):
        PlaybackSource(with_serials(config, "", "812687654321"), c, p)
    sim_container = write_recording(tmp_path / "c.db3", frames("SIMCONTAINER", 1, 400, config))
    with pytest.raises(RecordingError, match="holds the container camera's frames .serial SIMCONTAINER."):
        PlaybackSource(config, sim_container, p)


@pytest.mark.parametrize(("content", "match"), [
    (b"", "empty file"), (b"SQLite format 3\x00" + bytes(4000), "not a readable RealSense recording"),
    (None, "no such file"),
])
def test_playback_of_a_bad_file(recordings, config, tmp_path, content, match):
    p, *_ = recordings
    bad = tmp_path / "container.db3"
    if content is not None:
        bad.write_bytes(content)
    with pytest.raises(RecordingError, match=match) as info:
        PlaybackSource(config, p, bad)
    assert "\n" not in str(info.value)


def test_a_camera_that_stops_delivering_times_out(recordings):
    """The live path's "unplugged" timeout, on a recorded device that stops delivering (paused)."""
    p, *_ = recordings
    ctx = rs().context()
    handle = ctx.load_device(str(p))
    cam = RsCamera(ctx, "812612345678", "picker", 1280, 720, fps=0, timeout_s=0.3)
    cam.frame()
    handle.as_playback().pause()
    with pytest.raises(SourceError, match=r"picker camera 812612345678: no frame for 0.3 s \(unplugged\?\)") as info:
        for _ in range(3):  # frames the pipeline queued before the pause still arrive; then nothing does
            cam.frame()
    assert not isinstance(info.value, EndOfRecording)  # a camera that stops delivering is lost, not at its end
    handle.as_playback().resume()
    wait_until_stopped(handle.as_playback(), timeout_s=5.0)  # stopping a running player crashes now and then
    cam.close()
    with pytest.raises(SourceError, match="closed"):
        cam.frame()
    del handle


def test_live_source_selects_by_serial_among_listed_devices(recordings, config):
    """RealSenseSource on a context where recordings stand in for the two connected cameras."""
    p, c, pick, _ = recordings
    ctx = rs().context()
    handles = [ctx.load_device(str(p)), ctx.load_device(str(c))]
    assert {d.serial for d in list_devices(ctx)} == {"812612345678", "812687654321"}
    with pytest.raises(CameraUnavailable, match=r"picker_camera.serial is empty in the configuration "
                                                 r"\(pass --config station.toml.*; connected cameras"):
        RealSenseSource(config, context=ctx)
    with pytest.raises(CameraUnavailable, match="picker camera 111 .* is not connected"):
        RealSenseSource(with_serials(config, "111", "812687654321"), context=ctx)
    # Swapped serials: the picker role gets the container recording, exactly as a swapped cable would.
    src = RealSenseSource(with_serials(config, "812687654321", "812612345678"), context=ctx)
    assert src.name == "realsense" and src.picker_frame().serial == "812687654321"
    # Played in real time, as a camera streams: a frame may pass before the first read.
    got = src.container_frame()
    assert np.array_equal(got.depth_raw, pick[got.frame_number - pick[0].frame_number].depth_raw)
    for h in handles:
        wait_until_stopped(h.as_playback(), timeout_s=5.0)  # as above
    src.close()
    del handles


def test_no_camera_connected_is_one_line_and_non_zero(config):
    if list_devices():
        pytest.skip("a RealSense camera is connected")
    with pytest.raises(CameraUnavailable, match="no RealSense camera connected"):
        RealSenseSource(config)
    out = smartpack("devices")
    assert out.returncode == 1 and out.stderr == "smartpack devices: no RealSense camera connected\n"
    out = smartpack("record", "--source", "realsense", "--recordings", "/nonexistent/never-created")
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "no RealSense camera connected" in out.stderr
    assert not Path("/nonexistent/never-created").exists()


def test_devices_lists_recorded_serials(recordings):
    p, c, *_ = recordings
    out = smartpack("devices", "--recording", str(p), "--recording", str(c))
    assert out.returncode == 0, out.stderr
    assert "812612345678" in out.stdout and "812687654321" in out.stdout and str(p) in out.stdout
    out = smartpack("devices", "--recording", str(p.with_name("nothing.db3")))
    assert out.returncode == 2 and "no such file" in out.stderr


def test_a_continuous_recording_streams_to_the_live_view_in_order(recordings, config, tmp_path):
    """The live view takes frames from the same stream as the station: the decision frame is the
    one after the last frame shown (as with a live camera)."""
    p, c, pick, _ = recordings
    src = PlaybackSource(config, p, c)
    try:
        assert src.streams
        shown = None
        for _ in range(200):  # the player delivers asynchronously: poll, as the view does
            shown = src.preview_frame("picker")
            if shown is not None:
                break
            time.sleep(0.01)
        assert shown is not None and np.array_equal(shown.depth_raw, pick[0].depth_raw)
        assert np.array_equal(src.picker_frame().depth_raw, pick[1].depth_raw)
    finally:
        src.close()


def test_a_recorded_sessions_frames_are_not_streamed(recordings, config, tmp_path):
    """Each frame of a session recording belongs to the decision it was recorded for."""
    p, c, pick, _ = recordings
    for path in (p, c):
        (tmp_path / path.name).write_bytes(path.read_bytes())
    (tmp_path / "journal.jsonl").write_text("")
    src = PlaybackSource(config, tmp_path / p.name, tmp_path / c.name)
    try:
        assert not src.streams
        assert all(src.preview_frame("picker") is None for _ in range(20))
        assert np.array_equal(src.picker_frame().depth_raw, pick[0].depth_raw)
    finally:
        src.close()


def test_the_simulators_live_view_follows_the_scene_and_leaves_the_decision_frames_alone(config):
    from smartpack.domain import Placement
    from smartpack.sources.sim import PREVIEW_SCALE, SimSource

    viewed, unviewed = SimSource(config, rng=2), SimSource(config, rng=2)
    for src in (viewed, unviewed):
        src.present_item()
    a, b = viewed.preview_frame("container"), viewed.preview_frame("container")
    assert a.depth_raw.shape == (round(720 * PREVIEW_SCALE), round(1280 * PREVIEW_SCALE))
    assert (a.depth_raw > 0).mean() > 0.1 and not np.array_equal(a.depth_raw, b.depth_raw)  # fresh noise
    assert (viewed.preview_frame("picker").depth_raw > 0).any()
    # An item placed shows in the next view (nearer the camera where it stands).
    viewed.place(Placement(x_m=0.2, y_m=0.15, yaw_rad=0.0, w_m=0.1, h_m=0.1, d_m=0.1, h_thres_m=0.0, cost=0.0))
    after = viewed.preview_frame("container")
    near = (after.depth_raw > 0) & (b.depth_raw > 0) & (after.depth_raw + 50 < b.depth_raw)
    assert near.sum() > 100
    # The decision frames are those of an unviewed station with the same seed.
    unviewed.place(Placement(x_m=0.2, y_m=0.15, yaw_rad=0.0, w_m=0.1, h_m=0.1, d_m=0.1, h_thres_m=0.0, cost=0.0))
    assert np.array_equal(viewed.container_frame().depth_raw, unviewed.container_frame().depth_raw)
    with pytest.raises(ValueError, match="camera must be"):
        viewed.preview_frame("side")
