"""Camera faults on a schedule: a frame-source wrapper for tests and the soak run.

``FaultySource`` wraps any ``FrameSource`` and, at the camera requests its schedule names, makes
that camera fail the way real D435s do, then lets it come back:

- ``stall``: no frame for ``stall_s``, then the SourceError a live camera raises on its timeout;
- ``disconnect``: a SourceError at once (the USB link dropped);
- ``zeros``: a frame whose every pixel is 0 (no depth: lens covered, emitter off);
- ``wrong_size``: a frame of half the resolution (the camera came back in another mode);
- ``stale``: the camera's previous frame again, with its old timestamp (a frozen stream).

Everything else (the simulated operator's hooks, ``goods``, ``name``) is the wrapped source's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.sources.base import SourceError

FAULT_KINDS = ("stall", "disconnect", "zeros", "wrong_size", "stale")
CAMERAS = ("picker", "container")


@dataclass(frozen=True)
class Fault:
    """One fault: ``camera``'s requests ``at`` to ``at + requests - 1`` (0-based, counting every request
    of that camera) fail as ``kind`` says."""

    kind: str
    camera: str
    at: int
    requests: int = 1

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind: expected one of {', '.join(FAULT_KINDS)}, got {self.kind!r}")
        if self.camera not in CAMERAS:
            raise ValueError(f"fault camera: expected one of {', '.join(CAMERAS)}, got {self.camera!r}")
        if self.at < 0 or self.requests < 1:
            raise ValueError(f"fault {self.kind}: expected at >= 0 and requests >= 1, got {self.at}, {self.requests}")


@dataclass(frozen=True)
class Injected:
    """A fault that happened: which, and at which request of its camera."""

    fault: Fault
    request: int


def half_size(frame: DepthFrame) -> DepthFrame:
    """``frame`` at half its resolution (every other pixel; intrinsics scaled to match)."""
    k = frame.intrinsics
    small = Intrinsics(k.width // 2, k.height // 2, k.fx / 2, k.fy / 2, k.ppx / 2, k.ppy / 2)
    raw = np.ascontiguousarray(frame.depth_raw[: 2 * small.height : 2, : 2 * small.width : 2])
    return replace(frame, depth_raw=raw, intrinsics=small)


class FaultySource:
    """``source`` with the camera faults of ``schedule`` (module docstring).

    Args:
        source: the frame source to wrap.
        schedule: the faults; overlapping ones on one camera act as the first listed.
        stall_s: how long a ``stall`` waits before it raises (a live camera's timeout, shortened).
    """

    def __init__(self, source, schedule: list[Fault] | tuple[Fault, ...] = (), stall_s: float = 0.05):
        self.source = source
        self.schedule = tuple(schedule)
        self.stall_s = float(stall_s)
        self.requests = {camera: 0 for camera in CAMERAS}
        self.injected: list[Injected] = []
        self._last: dict[str, DepthFrame] = {}

    def __getattr__(self, name: str):
        return getattr(self.source, name)  # name, goods, present_item, place, ... of the wrapped source

    def picker_frame(self) -> DepthFrame:
        return self._frame("picker", self.source.picker_frame)

    def container_frame(self) -> DepthFrame:
        return self._frame("container", self.source.container_frame)

    def add(self, fault: Fault) -> None:
        """Schedule one more fault (its ``at`` counts from the camera's first request)."""
        self.schedule += (fault,)

    def _fault_now(self, camera: str, request: int) -> Fault | None:
        for fault in self.schedule:
            if fault.camera == camera and fault.at <= request < fault.at + fault.requests:
                return fault
        return None

    def _frame(self, camera: str, deliver) -> DepthFrame:
        request = self.requests[camera]
        self.requests[camera] += 1
        fault = self._fault_now(camera, request)
        if fault is not None and fault.kind == "stale" and camera not in self._last:
            fault = None  # nothing delivered yet that could be repeated
        if fault is None:
            frame = deliver()
            self._last[camera] = frame
            return frame
        self.injected.append(Injected(fault, request))
        if fault.kind == "stall":
            time.sleep(self.stall_s)
            raise SourceError(f"no frame for {self.stall_s:g} s (injected stall)")
        if fault.kind == "disconnect":
            raise SourceError("device disconnected (injected)")
        if fault.kind == "stale":
            return self._last[camera]
        frame = deliver()  # the camera delivers, but not what the station can use
        if fault.kind == "zeros":
            return replace(frame, depth_raw=np.zeros_like(frame.depth_raw))
        return half_size(frame)

    def close(self) -> None:
        self.source.close()
