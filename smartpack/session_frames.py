"""One camera's recording of a session, read by frame index: what replay and review read frames with.

``SessionFrames`` answers "frame N" for a reader that may jump about (review) or go forward
(replay). Beneath it, ``_FrameReader`` reads the recording in order, going on from a salvaged copy
of its intact part when it meets damage, and ``_PackedFrames`` keeps frames already read,
compressed, for a reader that goes back.
"""

from __future__ import annotations

import tempfile
import time
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from smartpack.geometry import DepthFrame
from smartpack.sources.playback import RecordingError, read_depth_frames, salvage_copy


class FrameUnavailable(Exception):
    """A frame the journal names that the recording does not hold (one-line reason)."""


class _PackedFrames:
    """Frames by index, zlib-compressed in memory (z16 depth packs ~5x)."""

    def __init__(self) -> None:
        self._packed: dict[int, tuple] = {}  # index -> (zlib bytes, intrinsics, depth scale, timestamp, serial, number)

    def __contains__(self, index: int) -> bool:
        return index in self._packed

    def put(self, index: int, frame: DepthFrame) -> None:
        meta = (frame.intrinsics, frame.depth_scale_m, frame.timestamp_s, frame.serial, frame.frame_number)
        self._packed[index] = (zlib.compress(frame.depth_raw.tobytes(), 1), *meta)

    def get(self, index: int) -> DepthFrame:
        data, K, scale, ts, serial, number = self._packed[index]
        raw = np.frombuffer(zlib.decompress(data), np.uint16).reshape(K.height, K.width)
        return DepthFrame(raw, K, scale, ts, serial, number)


class _FrameReader:
    """A recording read in order, frame by frame; going back restarts it.

    On damage it goes on once from a salvaged copy of the recording's intact part (one line in
    ``warnings``). Once its end or damage is met, ``held`` is how many frames it holds and
    ``holds`` says so for a message.
    """

    def __init__(self, path: Path, warnings: list[str]):
        self.path = path
        self.warnings = warnings
        self.held: int | None = None
        self.holds = ""
        self.first: DepthFrame | None = None
        self.last: tuple[int, DepthFrame] | None = None
        self._read_path = path
        self._it: Iterator[DepthFrame] | None = None
        self._next = 0
        self._tmp: tempfile.TemporaryDirectory | None = None
        if not path.is_file():
            self.held, self.holds = 0, "not a file" if path.exists() else "missing"

    def lacks(self, index: int) -> str:
        return f"{self.path.name}: {self.holds}; the journal names frame {index}"

    def read_to(self, index: int, on_frame) -> DepthFrame:
        """Frame ``index``, calling ``on_frame(i, frame)`` for each frame read on the way;
        FrameUnavailable when the recording does not hold it."""
        if self.held is not None and index >= self.held:
            raise FrameUnavailable(self.lacks(index))
        while True:
            try:
                return self._advance(index, on_frame)
            except RecordingError as exc:
                if not self._salvage(exc):
                    self._it = None  # the reader ended with the error
                    after = f" after {self._next} frame(s)" if self._next else ""
                    self.held, self.holds = self._next, self._reason(exc) + after
                    raise FrameUnavailable(self.lacks(index)) from None

    def _reason(self, exc: RecordingError) -> str:
        """The reader's message about this recording, without the path it read (a salvaged copy's, too)."""
        text = str(exc)
        for p in (self._read_path, self.path):
            if text.startswith(f"{p}: "):
                return text[len(f"{p}: "):]
        return text

    def _salvage(self, exc: RecordingError) -> bool:
        """Read on from the intact part of a damaged recording; False when nothing can be saved."""
        if self._tmp is not None:
            return False
        self._tmp = tempfile.TemporaryDirectory(prefix="smartpack-salvage-")
        try:
            read_path, _ = salvage_copy(self.path, Path(self._tmp.name))
            n = sum(1 for _ in read_depth_frames(read_path))
        except RecordingError:
            return False
        if n == 0:
            return False
        self.warnings.append(f"{self.path.name}: {self._reason(exc)}; using the {n} frame(s) before the damage")
        self._read_path, self._it, self._next = read_path, None, 0
        return True

    def _advance(self, index: int, on_frame) -> DepthFrame:
        if self._it is None or index < self._next:
            self.drain()
            self._it, self._next = read_depth_frames(self._read_path), 0
        while self._next <= index:
            try:
                frame = next(self._it)
            except StopIteration:
                self._it = None
                damaged = " before the damage" if self._read_path != self.path else ""
                self.held, self.holds = self._next, f"holds {self._next} frame(s){damaged}"
                raise FrameUnavailable(self.lacks(index)) from None
            on_frame(self._next, frame)
            if self._next == 0:
                self.first = frame
            self.last = (self._next, frame)
            self._next += 1
        return self.last[1]

    def drain(self) -> None:
        if self._it is None:
            return
        # Read to the end: a player stopped at its end is the teardown that never crashed
        # (docs/recordings.md, "Playback teardown"); one stopped mid-file crashed now and then.
        try:
            for frame in self._it:
                self.last = (self._next, frame)
                self._next += 1
        except RecordingError:
            pass  # the damage was reported where it was met, or lies past what the journal names
        self._it.close()
        self._it = None

    def close(self) -> None:
        self.drain()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


class SessionFrames:
    """One camera's recording of a session (``picker.db3`` or ``container.db3``), read by frame index.

    Replay and review both read a session's frames through this. Frames are read in order as they are
    asked for; a damaged recording is read on from a salvaged copy of its intact part (one line in
    ``warnings``). A frame the recording lacks (a missing, empty, damaged or short file) raises
    ``FrameUnavailable``, worded the same for every reader: ``"<file>: <what it holds>; the journal
    names frame N"``. ``read_s`` is the time spent reading, seconds.

    Args:
        path: the recording.
        keep: keep every frame read, zlib-compressed in memory, so going back reads nothing again
            (review); otherwise only the last frame is kept and going back restarts the reader (replay).
    """

    def __init__(self, path: Path, keep: bool = False):
        self.path = path
        self.keep = keep
        self.read_s = 0.0
        self.warnings: list[str] = []
        self._reader: _FrameReader | None = None  # opened at the first read
        self._packed = _PackedFrames()
        self._found_lacking = False

    @property
    def _frames(self) -> _FrameReader:
        if self._reader is None:
            self._reader = _FrameReader(self.path, self.warnings)
        return self._reader

    def first(self) -> DepthFrame | None:
        """The recording's first frame, None when it has none (the reason is ``get``'s to give)."""
        if self._frames.first is None:
            try:
                self.get(0)
            except FrameUnavailable:
                pass
        return self._frames.first

    @property
    def last(self) -> DepthFrame | None:
        """The last frame read; after ``close``, the recording's last readable frame."""
        last = None if self._reader is None else self._reader.last
        return None if last is None else last[1]

    def get(self, index: int) -> DepthFrame:
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise FrameUnavailable(f"{self.path.name}: the journal names frame {index!r}, which is no frame index")
        last = self._frames.last
        if last is not None and last[0] == index:
            return last[1]
        if index in self._packed:
            return self._packed.get(index)
        t0 = time.perf_counter()
        try:
            return self._frames.read_to(index, self._packed.put if self.keep else _ignore)
        finally:
            self.read_s += time.perf_counter() - t0

    def find(self, index: int | None) -> DepthFrame | None:
        """``get``, or None for no index or a frame the recording lacks: the first such frame is one
        line in ``warnings`` (a missing recording shows as blank views, and says so once)."""
        if index is None:
            return None
        try:
            return self.get(index)
        except FrameUnavailable as exc:
            if not self._found_lacking:
                self._found_lacking = True
                self.warnings.append(str(exc))
            return None

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()


def _ignore(index: int, frame: DepthFrame) -> None:
    pass
