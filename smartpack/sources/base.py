"""The frame-source interface: every source (simulator, recordings, live D435s) delivers DepthFrames."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

from smartpack.geometry import DepthFrame

if TYPE_CHECKING:  # for the annotation only: sources do not import the planner
    from smartpack.domain import Item


class SourceError(RuntimeError):
    """A camera or recording that stopped delivering frames, with a one-line reason."""


class EndOfRecording(SourceError):
    """A recording played to its end: it has no more frames. Not a fault, unlike every other
    SourceError (a camera that stopped delivering); the end of a playback ends its session."""

    def __init__(self, message: str, frames: int):
        super().__init__(message)
        self.frames = frames
        """How many frames the recording delivered."""


@runtime_checkable
class FrameSource(Protocol):
    """The station's two cameras: the picker camera (looking up) and the container camera (looking down)."""

    name: str
    """"sim", "playback" or "realsense"."""
    goods: tuple[Item, ...]
    """The assortment the items come from, when the source knows it (the simulator's catalog, a
    recorded session's), else empty and the station uses station.toml's ``planning.goods_m``; the
    planner looks ahead with them (docs/planning.md, "Lookahead")."""

    def picker_frame(self) -> DepthFrame:
        """The picker camera's next depth frame; raises SourceError when none can be had
        (EndOfRecording when its recording has no more)."""
        ...

    def container_frame(self) -> DepthFrame:
        """The container camera's next depth frame; raises SourceError when none can be had
        (EndOfRecording when its recording has no more)."""
        ...

    def close(self) -> None: ...


def preview_frame(source: FrameSource, camera: str) -> DepthFrame | None:
    """A frame of ``camera`` ("picker" or "container") for the live view only, or None when the source
    has none new (or no live view: the method is optional). Called from the dashboard's stream
    thread while the station waits; the decision frames still come from ``picker_frame`` and
    ``container_frame``."""
    method = getattr(source, "preview_frame", None)
    return method(camera) if method is not None else None
