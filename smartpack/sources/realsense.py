"""Live D435s as a frame source: each camera's depth stream through ``rs.pipeline``, selected by serial.

A recording loaded into an ``rs.context`` (``context.load_device``) is listed like a connected
camera: the tests stand recordings in for the two cameras, so the live path runs here without a
D435 (played in real time, as a camera streams). ``PlaybackSource`` reads recordings frame by
frame instead (``sources.player.RecordedDepth``) and shares ``StationCameras`` with the live source.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.realsense_sdk import rs, sdk_message
from smartpack.sources.base import SourceError
from smartpack.sources.player import POLL_MS

LIVE_FPS = 30  # the D435 depth stream at 1280x720 runs at 30 fps at most (datasheet)
FRAME_TIMEOUT_S = 5.0  # a D435 delivers every 33 ms; nothing for 5 s means it is gone (unplugged)


class CameraUnavailable(SourceError, ValueError):
    """A camera or recording that cannot be opened: a SourceError for the Station and a ValueError
    (one line, exit 2) for the command line."""


@dataclass(frozen=True)
class DeviceInfo:
    name: str
    serial: str
    firmware: str
    usb: str
    """USB type the camera is connected with ("3.2", "2.1"); empty for a recording."""
    file: str
    """The recording a playback device plays; empty for a camera."""


def _info(device, key) -> str:
    lib = rs()
    field = getattr(lib.camera_info, key)
    return device.get_info(field) if device.supports(field) else ""


def device_info(device) -> DeviceInfo:
    file = device.as_playback().file_name() if device.is_playback() else ""
    return DeviceInfo(
        _info(device, "name"), _info(device, "serial_number"), _info(device, "firmware_version"),
        _info(device, "usb_type_descriptor"), file,
    )


def list_devices(context=None) -> list[DeviceInfo]:
    """The RealSense devices ``context`` lists (default: the cameras connected to this machine)."""
    ctx = context if context is not None else rs().context()
    return [device_info(d) for d in ctx.query_devices()]


class RsCamera:
    """One camera's z16 depth stream, opened by serial among the devices of ``context``.

    Args:
        context: an ``rs.context`` listing the device (a connected camera, or a recording standing in for one).
        serial: the device's serial number.
        role: "picker" or "container", for messages.
        width, height: the depth stream's size (1280x720 on the station).
        fps: frame rate to ask for; 0 takes any.
        timeout_s: how long a frame may take before the camera counts as lost.
    """

    def __init__(self, context, serial: str, role: str, width: int, height: int, fps: int = LIVE_FPS,
                 timeout_s: float = FRAME_TIMEOUT_S):
        lib = rs()
        self.serial, self.role, self.timeout_s = serial, role, timeout_s
        self._pipeline = lib.pipeline(context)
        cfg = lib.config()
        cfg.enable_device(serial)
        cfg.enable_stream(lib.stream.depth, width, height, lib.format.z16, fps)
        try:
            profile = self._pipeline.start(cfg)
        except RuntimeError as exc:
            raise CameraUnavailable(
                f"{role} camera {serial}: cannot start a {width}x{height} z16 depth stream ({sdk_message(exc)})"
            ) from None
        self._started = True
        self._lock = threading.Lock()  # the station's reads and the live view's polls share the pipeline
        device = profile.get_device()
        try:
            self.depth_scale_m = float(device.first_depth_sensor().get_depth_scale())
        except RuntimeError:
            self.depth_scale_m = 0.001  # a recording without the depth-units option: the D4xx default
        stream = profile.get_stream(lib.stream.depth).as_video_stream_profile()
        i = stream.get_intrinsics()
        self.intrinsics = Intrinsics(i.width, i.height, i.fx, i.fy, i.ppx, i.ppy)
        self.frames_delivered = 0
        self.what = f"{role} camera {serial}"

    def frame(self) -> DepthFrame:
        """The next depth frame; SourceError when the camera is lost."""
        with self._lock:
            return self._frame()

    def poll(self) -> DepthFrame | None:
        """The next depth frame if one is ready now, else None (none yet, a lost camera, or the station
        reading this camera at the moment): for the live view, never waits."""
        if not self._lock.acquire(blocking=False):
            return None
        try:
            if not self._started:
                return None
            try:
                frames = self._pipeline.poll_for_frames()
            except RuntimeError:
                return None  # the station's next read says what happened
            depth = frames.get_depth_frame() if frames else None
            return self._depth_frame(depth) if depth else None
        finally:
            self._lock.release()

    def _frame(self) -> DepthFrame:
        if not self._started:
            raise SourceError(f"{self.what}: closed")
        waited_ms = 0.0
        while True:
            try:
                ok, frames = self._pipeline.try_wait_for_frames(POLL_MS)
            except RuntimeError as exc:
                raise SourceError(f"{self.what}: {sdk_message(exc)}") from None
            if ok:
                depth = frames.get_depth_frame()
                if depth:
                    break
                continue
            waited_ms += POLL_MS
            if waited_ms >= self.timeout_s * 1000.0:
                raise SourceError(f"{self.what}: no frame for {self.timeout_s:g} s (unplugged?)")
        return self._depth_frame(depth)

    def _depth_frame(self, depth) -> DepthFrame:
        self.frames_delivered += 1
        return DepthFrame(
            depth_raw=np.asanyarray(depth.get_data()).copy(),
            intrinsics=self.intrinsics,
            depth_scale_m=self.depth_scale_m,
            timestamp_s=depth.get_timestamp() / 1000.0,
            serial=self.serial,
            frame_number=int(depth.get_frame_number()),
        )

    def close(self) -> None:
        with self._lock:
            self._close()

    def _close(self) -> None:
        if self._started:
            self._started = False
            try:
                self._pipeline.stop()
            except RuntimeError:
                pass  # a camera unplugged while streaming cannot be stopped cleanly


class Camera(Protocol):
    """One camera of the station: ``RsCamera`` (live) or ``player.RecordedDepth`` (a recording)."""

    def frame(self) -> DepthFrame:
        """The next frame; SourceError when none can be had."""
        ...

    def poll(self) -> DepthFrame | None:
        """For the live view: the next frame if one is ready now, else None."""
        ...

    def close(self) -> None: ...


class StationCameras:
    """The picker and container cameras as a frame source (shared by live and playback).

    ``open_camera(role)`` opens the "picker" or "container" camera.
    """

    goods = ()  # cameras do not know the assortment: the station takes station.toml's planning.goods_m

    def __init__(self, name: str, open_camera: Callable[[str], Camera]):
        self.name = name
        self._cameras: dict[str, Camera] = {}
        try:
            for role in ("picker", "container"):
                self._cameras[role] = open_camera(role)
        except BaseException:
            self.close()
            raise

    def picker_frame(self) -> DepthFrame:
        return self._cameras["picker"].frame()

    def container_frame(self) -> DepthFrame:
        return self._cameras["container"].frame()

    def preview_frame(self, camera: str) -> DepthFrame | None:
        """For the live view: ``camera``'s next frame if one is ready now, else None (``RsCamera.poll``).

        It is taken from the same stream as the decision frames: the station decides on the frame
        that arrives after the press, as it would without the view."""
        cam = self._cameras.get(camera)
        return cam.poll() if cam is not None else None

    def close(self) -> None:
        for cam in self._cameras.values():
            cam.close()
        self._cameras = {}


class RealSenseSource(StationCameras):
    """The station's two live D435s, selected by the serials in station.toml (1280x720 z16, 30 fps).

    Raises CameraUnavailable (one line) when no camera is connected, a configured serial is not
    connected or not configured, or a stream cannot start; ``picker_frame``/``container_frame``
    raise SourceError when a camera stops delivering (unplugged: no frame within ``timeout_s``).
    """

    def __init__(self, config, context=None, timeout_s: float = FRAME_TIMEOUT_S):
        ctx = context if context is not None else rs().context()
        connected = [d.serial for d in list_devices(ctx)]
        if not connected:
            raise CameraUnavailable("no RealSense camera connected (plug in the two D435s; see smartpack devices)")
        serials = {"picker": config.picker_camera.serial, "container": config.container_camera.serial}
        for role, serial in serials.items():
            if not serial:
                raise CameraUnavailable(
                    f"no {role} camera serial: {role}_camera.serial is empty in the configuration (pass --config "
                    f"station.toml naming both cameras); connected cameras: {', '.join(connected)} "
                    "(smartpack devices lists them)"
                )
            if serial not in connected:
                raise CameraUnavailable(
                    f"{role} camera {serial} ({role}_camera.serial in station.toml) is not connected; "
                    f"connected: {', '.join(connected)}"
                )
        if serials["picker"] == serials["container"]:
            raise CameraUnavailable(
                f"station.toml: the picker and container cameras have the same serial {serials['picker']}"
            )

        def open_camera(role: str) -> RsCamera:
            intr = getattr(config, f"{role}_camera").intrinsics
            return RsCamera(ctx, serials[role], role, intr.width, intr.height, LIVE_FPS, timeout_s)

        super().__init__("realsense", open_camera)
        self._context = ctx  # the pipelines' devices are listed by it
