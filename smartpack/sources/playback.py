"""Playback of RealSense recordings (.db3 rosbag2 and the older .bag) as ``DepthFrame``s."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.realsense import rs

# Non-real-time playback gives no end-of-file event: poll in short waits, and call the file ended
# once the device reports it stopped; give up on a device that neither delivers nor stops.
POLL_MS = 50
STALL_TIMEOUT_MS = 5000


class RecordingError(ValueError):
    """A recording that cannot be read, with a one-line reason."""


def _check_file(path: Path) -> None:
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if not path.is_file():
        raise RecordingError(f"{path}: not a file")
    if path.suffix not in (".db3", ".bag"):
        raise RecordingError(f"{path}: expected a RealSense recording (.db3 or .bag), got '{path.suffix}'")
    if path.stat().st_size == 0:
        raise RecordingError(f"{path}: empty file")


def read_depth_frames(path: str | Path) -> Iterator[DepthFrame]:
    """Yield every depth frame of a recording in order, with its stream's intrinsics and serial.

    Raises RecordingError for a missing, empty, damaged or foreign file, or one with no depth stream.
    """
    path = Path(path)
    _check_file(path)
    lib = rs()
    pipeline = lib.pipeline()
    config = lib.config()
    try:
        config.enable_device_from_file(str(path), repeat_playback=False)
        profile = pipeline.start(config)
    except RuntimeError as exc:
        raise RecordingError(f"{path}: not a readable RealSense recording ({_one_line(exc)})") from None
    try:
        device = profile.get_device()
        playback = device.as_playback()
        playback.set_real_time(False)
        depth_profiles = [s for s in profile.get_streams() if s.stream_type() == lib.stream.depth]
        if not depth_profiles:
            raise RecordingError(f"{path}: the recording has no depth stream")
        has_serial = device.supports(lib.camera_info.serial_number)
        serial = device.get_info(lib.camera_info.serial_number) if has_serial else ""
        try:
            depth_scale_m = device.first_depth_sensor().get_depth_scale()
        except RuntimeError:
            depth_scale_m = 0.001  # a recording without the depth-units option: the D4xx default
        intrinsics = None
        while True:
            frames = _next_frames(pipeline, playback, lib)
            if frames is None:
                break
            depth = frames.get_depth_frame()
            if not depth:
                continue
            if intrinsics is None:
                i = depth.profile.as_video_stream_profile().intrinsics
                intrinsics = Intrinsics(i.width, i.height, i.fx, i.fy, i.ppx, i.ppy)
            if depth.profile.format() != lib.format.z16:
                raise RecordingError(f"{path}: depth stream format {depth.profile.format()} is not z16")
            data = np.asanyarray(depth.get_data()).copy()
            yield DepthFrame(
                depth_raw=data,
                intrinsics=intrinsics,
                depth_scale_m=float(depth_scale_m),
                timestamp_s=depth.get_timestamp() / 1000.0,
                serial=serial,
                frame_number=int(depth.get_frame_number()),
            )
    finally:
        pipeline.stop()


def _next_frames(pipeline, playback, lib):
    """The next frameset, or None at the end of the recording."""
    waited_ms = 0
    while waited_ms < STALL_TIMEOUT_MS:
        ok, frames = pipeline.try_wait_for_frames(POLL_MS)
        if ok:
            return frames
        if playback.current_status() == lib.playback_status.stopped:
            return None
        waited_ms += POLL_MS
    raise RecordingError(f"{playback.file_name()}: playback stalled (no frame for {STALL_TIMEOUT_MS / 1000:.0f} s)")


def _one_line(exc: BaseException) -> str:
    """The SDK's message on one line, without its request preamble and SQL text."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    text = text.split("Reason: ", 1)[-1]
    return re.sub(r" '(SELECT|INSERT|CREATE)[^']*'", "", text)
