"""The SDK's player of a recording, shared by ``read_depth_frames`` and the cameras of a playback.

Non-real-time playback gives no end-of-file event: a reader polls in short waits and calls the
file ended once the player stays stopped.
"""

from __future__ import annotations

import atexit
import queue
import sqlite3
import threading
import time
import weakref
from pathlib import Path

import numpy as np

from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.realsense_sdk import rs, sdk_message
from smartpack.sources.base import EndOfRecording, SourceError

POLL_MS = 50
"""One wait for a frame, milliseconds; between two, the player's status is checked."""

# The player also reports "stopped" for a moment right after it starts (2 of 40 starts here): the
# end of a recording is a player that stays stopped, with no frame, for this many polls in a row;
# when the file says more frames are to come, for LATE_STOPPED_POLLS (a starved player).
STOPPED_POLLS = 3
LATE_STOPPED_POLLS = 40


class RecordingError(ValueError):
    """A recording that cannot be read, with a one-line reason."""


def end_polls(remaining: int | None) -> int:
    """How many stopped polls in a row end the playback, given the frames still expected."""
    return STOPPED_POLLS if remaining is None or remaining <= 0 else LATE_STOPPED_POLLS


def recorded_frame_count(path: str | Path) -> int | None:
    """Depth frames in a .db3 by its message table (None for a .bag or an unreadable file)."""
    path = Path(path)
    if path.suffix != ".db3":
        return None
    try:
        with sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True) as db:
            (n,) = db.execute(
                "select count(*) from messages m join topics t on m.topic_id = t.id "
                "where t.name like '%/Depth_%/image/data%'"
            ).fetchone()
        db.close()
    except sqlite3.Error:
        return None
    return int(n)


def wait_until_stopped(playback, timeout_s: float = 1.0) -> None:
    """Let the player reach the end of the file before its sensor stops: stopping it while its reader
    thread still runs crashed processes now and then (benchmarks/playback_stress.py, docs/recordings.md,
    "Playback teardown")."""
    lib = rs()
    t_end = time.monotonic() + timeout_s
    while playback.current_status() != lib.playback_status.stopped and time.monotonic() < t_end:
        time.sleep(POLL_MS / 1000)


STALL_TIMEOUT_S = 20.0  # a file never stalls this long but on a starved machine (load 9 on 2 cores: seconds)
PREVIEW_WAIT_MS = 20  # the live view waits this long for a recording's next frame (the station's read waits on it)
FRAME_QUEUE = 4
"""Decoded frames held between the player and the reader; a full queue holds the player back."""


class RecordedDepth:
    """The depth stream of one recording loaded as a playback device: every recorded frame, in order.

    The player runs non-real-time from the start (``set_real_time(False)`` before the depth sensor
    starts) and hands each frame to a callback that copies it into a bounded queue; a full queue
    blocks the player, so a slow or late reader loses nothing. (A pipeline starts the player in
    real time, and frames it decodes before anyone reads them are dropped.)

    Args:
        device: an ``rs.device`` that ``is_playback()`` (``rs.context.load_device``).
        what: how messages name it ("picker recording /path/picker.db3", or the path).
        size_px: (width, height) the depth stream must have, or None for the recording's.
        timeout_s: how long the player may deliver nothing, while not at its end, before the
            recording counts as stalled (SourceError).

    Raises RecordingError for a recording with no z16 depth stream of that size.
    """

    def __init__(self, device, what: str, size_px: tuple[int, int] | None = None, timeout_s: float = STALL_TIMEOUT_S):
        lib = rs()
        self.what, self.timeout_s = what, timeout_s
        self.playback = device.as_playback()
        self._device = device  # the sensor lives while its device does
        self.serial = device.get_info(lib.camera_info.serial_number) if device.supports(
            lib.camera_info.serial_number) else ""
        try:
            sensor = device.first_depth_sensor()
        except RuntimeError:
            raise RecordingError(f"{what}: the recording has no depth stream") from None
        profiles = [p.as_video_stream_profile() for p in sensor.get_stream_profiles()
                    if p.stream_type() == lib.stream.depth]
        if size_px is not None:
            profiles = [p for p in profiles if (p.width(), p.height()) == tuple(size_px)]
        if not profiles:
            wanted = "" if size_px is None else f" {size_px[0]}x{size_px[1]}"
            raise RecordingError(f"{what}: the recording has no{wanted} depth stream")
        profile = profiles[0]
        if profile.format() != lib.format.z16:
            raise RecordingError(f"{what}: depth stream format {profile.format()} is not z16")
        try:
            self.depth_scale_m = float(sensor.get_depth_scale())
        except RuntimeError:
            self.depth_scale_m = 0.001  # a recording without the depth-units option: the D4xx default
        i = profile.get_intrinsics()
        self.intrinsics = Intrinsics(i.width, i.height, i.fx, i.fy, i.ppx, i.ppy)
        self.expected = recorded_frame_count(self.playback.file_name())
        self.frames_delivered = 0
        self._queue: queue.Queue = queue.Queue(maxsize=FRAME_QUEUE)
        self._closing = threading.Event()
        self._lock = threading.Lock()  # the station's reads and the live view's polls take from one queue
        self._sensor = sensor
        self._player_thread: int | None = None  # the SDK thread that calls _on_frame
        self.playback.set_real_time(False)
        try:
            sensor.open(profile)
        except RuntimeError as exc:
            raise RecordingError(f"{what}: cannot play the depth stream ({sdk_message(exc)})") from None
        try:
            sensor.start(self._on_frame)
        except RuntimeError as exc:
            sensor.close()
            raise RecordingError(f"{what}: cannot play the depth stream ({sdk_message(exc)})") from None
        self._started = True
        _OPEN.add(self)

    def _on_frame(self, frame) -> None:
        """The player's thread: copy the frame out of the SDK and wait for room in the queue."""
        self._player_thread = threading.get_ident()
        item = (np.asanyarray(frame.get_data()).copy(), frame.get_timestamp() / 1000.0, int(frame.get_frame_number()))
        while not self._closing.is_set():
            try:
                self._queue.put(item, timeout=POLL_MS / 1000)
                return
            except queue.Full:
                continue

    @property
    def at_end(self) -> bool:
        return self.expected is not None and self.frames_delivered >= self.expected

    def frame(self) -> DepthFrame:
        """The next frame; EndOfRecording after the last, SourceError when the player stalls or was closed."""
        with self._lock:
            return self._frame()

    def _frame(self) -> DepthFrame:
        if not self._started:
            raise SourceError(f"{self.what}: closed")
        if self.at_end:
            raise self._end()
        lib = rs()
        remaining = None if self.expected is None else self.expected - self.frames_delivered
        waited_ms, stopped = 0, 0
        while True:
            try:
                return self._depth_frame(self._queue.get(timeout=POLL_MS / 1000))
            except queue.Empty:
                pass
            if self._closing.is_set():  # close() from another thread waits for this read
                raise SourceError(f"{self.what}: closed")
            stopped = stopped + 1 if self.playback.current_status() == lib.playback_status.stopped else 0
            # A player that stays stopped is at the end; a fresh one (a .bag's at once) reports
            # "stopped" before its first frame, so before one arrives the end waits as when more are due.
            if stopped >= (end_polls(remaining) if self.frames_delivered else LATE_STOPPED_POLLS):
                raise self._end()
            waited_ms += POLL_MS
            if waited_ms >= self.timeout_s * 1000:
                raise SourceError(f"{self.what}: no frame for {self.timeout_s:g} s (playback stalled)")

    def poll(self, wait_ms: int = PREVIEW_WAIT_MS) -> DepthFrame | None:
        """The next frame if one is ready within ``wait_ms`` (the player, starved on a loaded machine,
        may not have decoded it yet), else None: none yet, the end, or the station reading right now.
        For the live view."""
        if not self._lock.acquire(blocking=False):
            return None
        try:
            if not self._started or self.at_end:
                return None
            return self._depth_frame(self._queue.get(timeout=wait_ms / 1000))
        except queue.Empty:
            return None
        finally:
            self._lock.release()

    def _depth_frame(self, item) -> DepthFrame:
        data, timestamp_s, number = item
        self.frames_delivered += 1
        return DepthFrame(depth_raw=data, intrinsics=self.intrinsics, depth_scale_m=self.depth_scale_m,
                          timestamp_s=timestamp_s, serial=self.serial, frame_number=number)

    def _end(self) -> EndOfRecording:
        return EndOfRecording(f"{self.what}: end of recording after {self.frames_delivered} frames",
                              self.frames_delivered)

    def close(self) -> None:
        """Stop the player; one played to its end is let reach "stopped" first (``wait_until_stopped``).

        Required: the SDK's callback keeps an open reader alive, with its threads and file; readers
        still open when Python exits are closed then (a player thread left in the callback aborts the
        interpreter's shutdown)."""
        self._closing.set()  # a callback waiting for room returns, a read in progress gives up
        with self._lock:
            self._close()

    def _close(self) -> None:
        if not self._started:
            return
        self._started = False
        _OPEN.discard(self)
        if threading.get_ident() == self._player_thread:
            # Closed on the player's own thread (a garbage collection inside the callback): neither
            # can the player reach "stopped" nor its sensor stop while this thread is in the callback.
            threading.Thread(target=self._stop_sensor, args=(self.at_end,), daemon=True).start()
        else:
            self._stop_sensor(self.at_end)

    def _stop_sensor(self, at_end: bool) -> None:
        if at_end:
            wait_until_stopped(self.playback)
        for step in (self._sensor.stop, self._sensor.close):
            try:
                step()
            except RuntimeError:
                pass


_OPEN: weakref.WeakSet[RecordedDepth] = weakref.WeakSet()
"""The readers not closed yet."""


@atexit.register
def _close_open_readers() -> None:
    for reader in list(_OPEN):
        reader.close()
