"""RealSense recordings (.db3 rosbag2, readable by the RealSense SDK and Viewer) of depth frames.

Writing goes through ``rs.recorder`` on an ``rs.software_device`` that presents itself as the
camera that took the frames (its serial, intrinsics and depth unit), so a recording of simulated
frames plays back exactly like a recording of a live D435.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

import numpy as np

from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.realsense import rs


class DepthRecorder:
    """Writes ``DepthFrame``s of one camera to a RealSense recording.

    Every frame must have the intrinsics, depth scale and serial given here. Close (or use as a
    context manager) to finish the file.
    """

    def __init__(self, path: str | Path, intrinsics: Intrinsics, depth_scale_m: float, serial: str, fps: int = 30):
        lib = rs()
        self.path = Path(path)
        if self.path.suffix != ".db3":
            raise ValueError(f"{self.path}: recordings are written as .db3 (rosbag2), got '{self.path.suffix}'")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.intrinsics, self.depth_scale_m, self.serial = intrinsics, depth_scale_m, serial
        self._device = lib.software_device()
        self._device.register_info(lib.camera_info.name, "Intel RealSense D435")
        self._device.register_info(lib.camera_info.serial_number, serial or "0")
        self._device.register_info(lib.camera_info.product_line, "D400")
        self._sensor = self._device.add_sensor("Stereo Module")
        rs_intr = lib.intrinsics()
        rs_intr.width, rs_intr.height = intrinsics.width, intrinsics.height
        rs_intr.fx, rs_intr.fy, rs_intr.ppx, rs_intr.ppy = intrinsics.fx, intrinsics.fy, intrinsics.ppx, intrinsics.ppy
        rs_intr.model = lib.distortion.brown_conrady
        rs_intr.coeffs = [0.0] * 5
        stream = lib.video_stream()
        stream.type, stream.index, stream.uid = lib.stream.depth, 0, 0
        stream.width, stream.height, stream.fps, stream.bpp = intrinsics.width, intrinsics.height, fps, 2
        stream.fmt, stream.intrinsics = lib.format.z16, rs_intr
        self._profile = self._sensor.add_video_stream(stream).as_video_stream_profile()
        self._sensor.add_read_only_option(lib.option.depth_units, float(depth_scale_m))
        self._recorder = lib.recorder(str(self.path), self._device)
        self._queue = lib.frame_queue(4)
        self._sensor.open(self._profile)
        self._sensor.start(self._queue)
        self._count = 0
        self._closed = False

    def write(self, frame: DepthFrame) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: recorder is closed")
        if frame.intrinsics != self.intrinsics or frame.serial != self.serial:
            raise ValueError(f"{self.path}: frame from another camera ({frame.serial}) than the recording's")
        if not np.isclose(frame.depth_scale_m, self.depth_scale_m):
            raise ValueError(f"{self.path}: frame depth scale {frame.depth_scale_m} != {self.depth_scale_m}")
        lib = rs()
        sw = lib.software_video_frame()  # a new one every frame: reusing one crashes the SDK
        sw.pixels = np.ascontiguousarray(frame.depth_raw)
        sw.bpp, sw.stride = 2, 2 * self.intrinsics.width
        sw.timestamp = frame.timestamp_s * 1000.0
        sw.domain = lib.timestamp_domain.hardware_clock
        sw.frame_number = frame.frame_number or self._count + 1
        sw.profile = self._profile
        self._sensor.on_video_frame(sw)
        self._queue.wait_for_frame(5000)  # the recorder has taken the frame once it is delivered
        self._count += 1

    @property
    def frames_written(self) -> int:
        return self._count

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._sensor.stop()
        self._sensor.close()
        # The file is finalised when the recorder is released.
        del self._recorder
        del self._sensor
        del self._device

    def __enter__(self) -> DepthRecorder:
        return self

    def __exit__(self, exc_type: type | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def write_recording(path: str | Path, frames: list[DepthFrame]) -> Path:
    """Write ``frames`` (all from one camera) to a new recording at ``path``."""
    if not frames:
        raise ValueError("write_recording: no frames to write")
    f0 = frames[0]
    with DepthRecorder(path, f0.intrinsics, f0.depth_scale_m, f0.serial) as rec:
        for frame in frames:
            rec.write(frame)
    return Path(path)
