"""The player of a recording (``RecordedDepth``): every frame in order, however late or slow the reader."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.realsense_sdk import rs
from smartpack.recording import write_recording
from smartpack.sources.base import EndOfRecording, SourceError
from smartpack.sources.player import FRAME_QUEUE, RecordedDepth, RecordingError, recorded_frame_count

N_FRAMES = 3 * FRAME_QUEUE  # more than the queue holds: a reader that fell behind would lose some


@pytest.fixture()
def recording(tmp_path):
    intr = Intrinsics(64, 48, 50.0, 50.0, 32.0, 24.0)
    frames = [DepthFrame(np.full((48, 64), 500 + i, np.uint16), intr, 0.001, timestamp_s=1.0 + i / 30,
                         serial="REC1", frame_number=i + 1) for i in range(N_FRAMES)]
    return write_recording(tmp_path / "picker.db3", frames), frames


def open_player(path, **kw) -> tuple[object, RecordedDepth]:
    ctx = rs().context()
    return ctx, RecordedDepth(ctx.load_device(str(path)), f"recording {path}", **kw)


def test_a_late_and_slow_reader_gets_every_frame(recording):
    path, frames = recording
    _ctx, player = open_player(path)
    time.sleep(0.5)  # the player decodes ahead as soon as it starts; a full queue holds it back
    got = []
    try:
        while True:
            got.append(player.frame())
            time.sleep(0.02)
    except EndOfRecording as end:
        assert end.frames == N_FRAMES
    player.close()
    assert [f.frame_number for f in got] == [f.frame_number for f in frames]
    assert all(np.array_equal(a.depth_raw, b.depth_raw) for a, b in zip(got, frames, strict=True))
    assert got[0].intrinsics == frames[0].intrinsics and got[0].serial == "REC1"
    with pytest.raises(SourceError, match="closed"):
        player.frame()


def test_a_paused_recording_stalls_rather_than_ends(recording):
    path, _ = recording
    _ctx, player = open_player(path, timeout_s=0.3)
    player.frame()
    player.playback.pause()
    with pytest.raises(SourceError, match=r"no frame for 0.3 s \(playback stalled\)") as info:
        for _ in range(N_FRAMES):  # frames decoded before the pause still arrive; then nothing does
            player.frame()
    assert not isinstance(info.value, EndOfRecording)
    player.close()


def test_the_live_view_poll_takes_from_the_same_stream(recording):
    path, frames = recording
    _ctx, player = open_player(path)
    first = player.poll(wait_ms=2000)
    second = player.frame()
    assert (first.frame_number, second.frame_number) == (1, 2)
    player.close()
    assert player.poll() is None


def test_a_stream_of_another_size_is_refused(recording):
    path, _ = recording
    with pytest.raises(RecordingError, match=r"recording .*picker.db3: the recording has no 1280x720 depth stream"):
        open_player(path, size_px=(1280, 720))


def test_close_from_another_thread_ends_a_read_at_once(recording):
    path, _ = recording
    _ctx, player = open_player(path, timeout_s=30.0)
    player.frame()
    player.playback.pause()  # the station's read below waits for a frame that does not come
    got = {}

    def station():
        try:
            while True:
                player.frame()
        except SourceError as exc:
            got["error"] = str(exc)

    reader = threading.Thread(target=station)
    reader.start()
    time.sleep(0.3)
    player.close()
    reader.join(timeout=10)
    assert not reader.is_alive() and got["error"].endswith(": closed")


def test_the_frame_count_of_a_path_with_uri_characters(tmp_path, recording):
    path, frames = recording
    odd = tmp_path / "run#2?x" / "picker.db3"
    odd.parent.mkdir()
    odd.write_bytes(path.read_bytes())
    assert recorded_frame_count(odd) == len(frames)


@pytest.mark.subprocess
def test_a_reader_left_open_at_exit_does_not_abort_the_process(recording):
    """The SDK's player thread waits in the Python callback; at exit the open readers are closed first."""
    path, _ = recording
    script = (f"from smartpack.realsense_sdk import rs\nfrom smartpack.sources.player import RecordedDepth\n"
              f"ctx = rs().context()\nr = RecordedDepth(ctx.load_device({str(path)!r}), 'picker')\nr.frame()\n")
    for _ in range(3):  # without the close at exit each of these aborted (SIGABRT) here
        run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
        assert run.returncode == 0, run.stderr[-500:]
