"""What the station takes from a camera: frames of one resolution whose timestamps advance.

A camera that restarts in another mode delivers frames of another size (its recording, and the
calibration, are of the first); a frozen stream delivers its last frame again. Either is a fault
of the camera, not a view of the world: ``FrameChecks`` raises the SourceError a lost camera
raises, so the station says so, journals it and waits for Retry, and never plans on such a frame.
"""

from __future__ import annotations

from smartpack.geometry import DepthFrame
from smartpack.sources.base import SourceError


class FrameChecks:
    """Checks every frame of a session's cameras (module docstring)."""

    def __init__(self) -> None:
        self._size: dict[str, tuple[int, int]] = {}
        self._last_s: dict[str, float] = {}

    def __call__(self, camera: str, frame: DepthFrame) -> DepthFrame:
        """``frame`` of ``camera`` ("picker" or "container") if the station may use it; else SourceError.

        The first frame of each camera sets its resolution. A source without a clock (timestamps 0)
        is not checked for staleness.
        """
        k = frame.intrinsics
        size = (k.width, k.height)
        first = self._size.setdefault(camera, size)
        if size != first:
            raise SourceError(f"a {size[0]}x{size[1]} frame where this camera's frames are {first[0]}x{first[1]} "
                              "(restarted in another mode?)")
        last = self._last_s.get(camera)
        t = frame.timestamp_s
        if last is not None and t and t <= last:
            raise SourceError(f"stale frame: its timestamp {t:.3f} s is not after the last frame's {last:.3f} s "
                              "(a frozen stream?)")
        if t:
            self._last_s[camera] = t
        return frame
