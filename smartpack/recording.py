"""RealSense recordings (.db3 rosbag2, readable by the RealSense SDK and Viewer) and session recordings.

Writing goes through ``rs.recorder`` on an ``rs.software_device`` that presents itself as the
camera that took the frames (its serial, intrinsics and depth unit), so a recording of simulated
frames plays back exactly like a recording of a live D435.

``rs.recorder`` is not crash-safe: it writes from a background thread, with SQLite's journal off
and no fsync, so a process killed with ``kill -9`` loses the frames the writer had not reached yet
(about half of them at 30 fps in our test) and a kill inside a write can tear the file. A session
recording therefore writes every frame through its own short-lived ``rs.recorder`` into a
one-frame segment, closes it (the SDK finalises the file synchronously), and appends the segment's
messages to the camera's ``.db3`` in one SQLite transaction with a rollback journal and full
fsync. The camera's ``.db3`` is an ordinary SDK recording after every frame; a kill during an
append leaves a hot journal, which ``sources.playback`` rolls back on a private copy
(docs/recordings.md).
"""

from __future__ import annotations

import datetime as _dt
import errno
import json
import math
import os
import re
import resource
import shutil
import sqlite3
import threading
import time
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from smartpack.domain import Item
from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.journal import schema as ev
from smartpack.realsense_sdk import rs

CAMERAS = ("picker", "container")
# A session name is one plain path component: no separators, no "..", no hidden names.
_SESSION_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
# Topics of the per-frame messages in the SDK's rosbag2 layout; everything else is the device
# description, written once at the start of a recording.
_FRAME_TOPIC = "%/image/%"
# read_journal's reason for a last line a kill cut short (everything before it is intact).
TORN_LINE = "incomplete line (torn by a kill?)"


class _SoftwareCamera:
    """An ``rs.software_device`` with one z16 depth stream that presents itself as ``serial``."""

    def __init__(self, intrinsics: Intrinsics, depth_scale_m: float, serial: str, fps: int = 30):
        lib = rs()
        self.intrinsics, self.depth_scale_m, self.serial = intrinsics, float(depth_scale_m), serial
        self.device = lib.software_device()
        self.device.register_info(lib.camera_info.name, "Intel RealSense D435")
        self.device.register_info(lib.camera_info.serial_number, serial or "0")
        self.device.register_info(lib.camera_info.product_line, "D400")
        self.sensor = self.device.add_sensor("Stereo Module")
        rs_intr = lib.intrinsics()
        rs_intr.width, rs_intr.height = intrinsics.width, intrinsics.height
        rs_intr.fx, rs_intr.fy, rs_intr.ppx, rs_intr.ppy = intrinsics.fx, intrinsics.fy, intrinsics.ppx, intrinsics.ppy
        rs_intr.model = lib.distortion.brown_conrady
        rs_intr.coeffs = [0.0] * 5
        stream = lib.video_stream()
        stream.type, stream.index, stream.uid = lib.stream.depth, 0, 0
        stream.width, stream.height, stream.fps, stream.bpp = intrinsics.width, intrinsics.height, fps, 2
        stream.fmt, stream.intrinsics = lib.format.z16, rs_intr
        self.profile = self.sensor.add_video_stream(stream).as_video_stream_profile()
        self.sensor.add_read_only_option(lib.option.depth_units, float(depth_scale_m))
        self.queue = lib.frame_queue(4)
        self.streaming = False

    def check(self, frame: DepthFrame, where: Path) -> None:
        if frame.intrinsics != self.intrinsics or frame.serial != self.serial:
            raise ValueError(f"{where}: frame from another camera ({frame.serial}) than the recording's")
        if not np.isclose(frame.depth_scale_m, self.depth_scale_m):
            raise ValueError(f"{where}: frame depth scale {frame.depth_scale_m} != {self.depth_scale_m}")

    def start(self) -> None:
        self.sensor.open(self.profile)
        self.sensor.start(self.queue)
        self.streaming = True

    def stop(self) -> None:
        if self.streaming:
            self.streaming = False
            self.sensor.stop()
            self.sensor.close()

    def send(self, frame: DepthFrame, frame_number: int) -> None:
        lib = rs()
        sw = lib.software_video_frame()  # a new one every frame: reusing one crashes the SDK
        sw.pixels = np.ascontiguousarray(frame.depth_raw)
        sw.bpp, sw.stride = 2, 2 * self.intrinsics.width
        sw.timestamp = frame.timestamp_s * 1000.0
        sw.domain = lib.timestamp_domain.hardware_clock
        sw.frame_number = frame_number
        sw.profile = self.profile
        self.sensor.on_video_frame(sw)
        self.queue.wait_for_frame(5000)  # the recorder has taken the frame once it is delivered


class DepthRecorder:
    """Writes ``DepthFrame``s of one camera to a RealSense recording.

    Every frame must have the intrinsics, depth scale and serial given here. Close (or use as a
    context manager) to finish the file. Not crash-safe (see the module docstring): for a
    recording that survives a kill, use ``DurableRecording``.
    """

    def __init__(self, path: str | Path, intrinsics: Intrinsics, depth_scale_m: float, serial: str, fps: int = 30):
        self.path = Path(path)
        if self.path.suffix != ".db3":
            raise ValueError(f"{self.path}: recordings are written as .db3 (rosbag2), got '{self.path.suffix}'")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.intrinsics, self.depth_scale_m, self.serial = intrinsics, depth_scale_m, serial
        self._camera = _SoftwareCamera(intrinsics, depth_scale_m, serial, fps)
        self._recorder = rs().recorder(str(self.path), self._camera.device)
        self._camera.start()
        self._count = 0
        self._closed = False

    def write(self, frame: DepthFrame) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: recorder is closed")
        self._camera.check(frame, self.path)
        self._camera.send(frame, frame.frame_number or self._count + 1)
        self._count += 1

    @property
    def frames_written(self) -> int:
        return self._count

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._camera.stop()
        # The file is finalised when the recorder is released.
        del self._recorder
        del self._camera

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


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


_FRAMES_ROOM = 64 * 2**20  # bytes: a few frames' room (a 1280 x 720 z16 frame is 1.8 MB before compression)


def _no_room(path: Path, needed_bytes: int = _FRAMES_ROOM) -> OSError | None:
    """The OSError behind a recording write that failed for want of room, or None: a full disk, or a file
    size limit (``ulimit -f``; the SDK then writes nothing and SQLite says only "disk I/O error")."""
    if shutil.disk_usage(path.parent).free < _FRAMES_ROOM:
        return OSError(errno.ENOSPC, "no space left on the device to record a frame", str(path.parent))
    limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    size = path.stat().st_size if path.exists() else 0
    if limit != resource.RLIM_INFINITY and size + needed_bytes > limit:
        return OSError(errno.EFBIG, f"the file size limit ({limit} bytes, ulimit -f) leaves no room to record a frame",
                       str(path))
    return None


def _no_frame_written(segment: Path) -> Exception:
    """The error for a segment the SDK left without a frame: on a full disk it fails silently."""
    return _no_room(segment) or RuntimeError(f"{segment}: the SDK wrote no frame into the segment")


def _unwritable(path: Path) -> OSError | None:
    """The OSError that stops a file being created at ``path`` (a read-only or full folder), or None."""
    try:
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
    except FileExistsError:
        return None
    except OSError as exc:
        return exc
    path.unlink()
    return None


class DurableRecording:
    """A RealSense recording of one camera that grows one frame at a time and survives a kill.

    When ``append`` returns, the frame is on disk and ``path`` is a complete SDK recording of every
    frame appended so far. Refuses to overwrite an existing file.
    """

    def __init__(self, path: str | Path, intrinsics: Intrinsics, depth_scale_m: float, serial: str, fps: int = 30):
        self.path = Path(path)
        if self.path.suffix != ".db3":
            raise ValueError(f"{self.path}: recordings are written as .db3 (rosbag2), got '{self.path.suffix}'")
        if self.path.exists():
            raise ValueError(f"{self.path}: exists already (a recording is never overwritten)")
        self._segment = self.path.with_name(f".{self.path.stem}.segment.db3")
        self._camera = _SoftwareCamera(intrinsics, depth_scale_m, serial, fps)
        self._count = 0
        self._t0 = time.monotonic()
        self._db: sqlite3.Connection | None = None
        self._topics: dict[str, int] = {}
        self._last_ns = 0

    @property
    def frames_written(self) -> int:
        return self._count

    def append(self, frame: DepthFrame) -> int:
        """Write ``frame`` durably; returns its index (0-based) in the recording."""
        if self._camera is None:
            raise ValueError(f"{self.path}: recording is closed")
        self._camera.check(frame, self.path)
        self._segment.unlink(missing_ok=True)  # left by a kill between segment and append
        try:
            recorder = rs().recorder(str(self._segment), self._camera.device)
        except RuntimeError as exc:  # the SDK says only "unable to open database file"
            raise _unwritable(self._segment) or exc from exc
        try:
            self._camera.start()
            self._camera.send(frame, frame.frame_number or self._count + 1)
        finally:
            self._camera.stop()
            del recorder  # finalises the segment file before returning
        try:
            if self._count == 0:
                self._create_from_segment()
            else:
                self._append_segment()
        finally:
            self._segment.unlink(missing_ok=True)
        self._count += 1
        return self._count - 1

    def _create_from_segment(self) -> None:
        tmp = self.path.with_name(f".{self.path.stem}.new.db3")
        shutil.copyfile(self._segment, tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        try:
            os.link(tmp, self.path)  # atomic, and unlike a rename it never replaces an existing file
        except FileExistsError:
            raise ValueError(f"{self.path}: exists already (a recording is never overwritten)") from None
        finally:
            tmp.unlink()
        _fsync_dir(self.path.parent)
        self._last_ns = self._frame_times(self._segment)[1]

    @staticmethod
    def _frame_times(path: Path) -> tuple[int, int, int]:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
            n, lo, hi = db.execute(
                "select count(*), min(m.timestamp), max(m.timestamp) from messages m join topics t "
                "on m.topic_id = t.id where t.name like ?", (_FRAME_TOPIC,)
            ).fetchone()
        db.close()
        if not n:
            raise _no_frame_written(path)
        return n, lo, hi

    def _append_segment(self) -> None:
        # Read the segment first: a transaction over an attached database would make SQLite write a
        # super-journal, and the appended file's recovery would then depend on a second file.
        with sqlite3.connect(f"file:{self._segment}?mode=ro", uri=True) as seg:
            rows = seg.execute(
                "select t.name, m.timestamp, m.data from messages m join topics t on m.topic_id = t.id "
                "where t.name like ? order by m.id", (_FRAME_TOPIC,)
            ).fetchall()
        seg.close()
        if not rows:
            raise _no_frame_written(self._segment)
        if self._db is None:
            self._db = sqlite3.connect(self.path, isolation_level=None)
            self._db.execute("pragma journal_mode=delete")
            self._db.execute("pragma synchronous=full")
            self._topics = dict(self._db.execute("select name, id from topics"))
        db = self._db
        missing = sorted({name for name, _, _ in rows} - set(self._topics))
        if missing:
            raise RuntimeError(f"{self.path}: the segment has a topic the recording lacks ({missing[0]})")
        seg_lo = min(ts for _, ts, _ in rows)
        seg_hi = max(ts for _, ts, _ in rows)
        # Message times run on the session's clock (the SDK's player orders by them).
        start_ns = max(self._last_ns + 1, int((time.monotonic() - self._t0) * 1e9))
        db.execute("begin immediate")
        try:
            db.executemany(
                "insert into messages (topic_id, timestamp, data) values (?, ?, ?)",
                [(self._topics[name], ts - seg_lo + start_ns, data) for name, ts, data in rows],
            )
            db.execute("commit")
        except BaseException as exc:
            if db.in_transaction:  # SQLite rolls back by itself on a full disk; a second rollback would hide why
                db.execute("rollback")
            room = _no_room(self.path, sum(len(d) for _, _, d in rows)) if isinstance(exc, sqlite3.Error) else None
            if room is not None:
                raise room from exc
            raise
        self._last_ns = start_ns + seg_hi - seg_lo

    def close(self) -> None:
        if self._db is not None:
            self._db.close()
            self._db = None
        self._camera = None


def session_dir(root: str | Path, session: str) -> Path:
    """``root/session`` for a plain session name; ValueError for a name that is a path or hidden."""
    if not isinstance(session, str) or not _SESSION_NAME.fullmatch(session) or ".." in session:
        raise ValueError(
            f"session name: expected letters, digits, '-', '_' or '.' (at most 64, not starting with '.'), "
            f"got {session!r}"
        )
    root = Path(root)
    path = root / session
    if path.resolve().parent != root.resolve():
        raise ValueError(f"session name: {session!r} leads outside {root}")
    return path


def resolve_session(spec: str | Path, root: str | Path = "recordings") -> Path:
    """A session directory from a name under ``root`` or from a path to an existing session."""
    p = Path(spec)
    if p.is_dir() and (p / "journal.jsonl").exists():
        return p
    if len(p.parts) == 1:
        path = session_dir(root, str(spec))
        if not path.is_dir():
            raise ValueError(f"session {spec!r}: no such session in {root}/")
        return path
    raise ValueError(f"{spec}: not a session directory (expected a directory holding journal.jsonl)")


class SessionRecorder:
    """Records one station session: ``root/<session>/`` with journal.jsonl, picker.db3, container.db3, station.toml.

    Every ``log`` line and every ``record_frame`` is on disk before the call returns, so a session
    killed at any moment keeps everything recorded before the kill (docs/recordings.md).

    Args:
        root: the recordings directory (created if missing).
        session: a plain name; default the UTC time, e.g. ``20261212-013000``. A name that is a
            path or that exists already is refused: nothing is ever overwritten.
        config: the ``StationConfig`` in force; written as ``station.toml``.
    """

    def __init__(self, root: Path | str, session: str | None, config) -> None:
        root = Path(root)
        root.mkdir(parents=True, exist_ok=True)
        if session is None:
            stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%d-%H%M%S")
            session, n = stamp, 1
            while (root / session).exists():
                n += 1
                session = f"{stamp}-{n}"
        self.path = session_dir(root, session)
        self.session = session
        try:
            self.path.mkdir()
        except FileExistsError:
            raise ValueError(f"session {session!r}: {self.path} exists already (never overwritten)") from None
        (self.path / "station.toml").write_text(config.to_toml())
        with open(self.path / "station.toml", "rb") as f:
            os.fsync(f.fileno())
        self._fd = os.open(self.path / "journal.jsonl", os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
        _fsync_dir(self.path)
        self._seq = 0
        self._lock = threading.RLock()  # the dashboard may log from its worker threads
        self._config = config
        self._recordings: dict[str, DurableRecording] = {}
        self.header = self.log(ev.JOURNAL, format=ev.JOURNAL_FORMAT, session=session)
        """The journal's first record."""

    def log(self, event: str, **fields: Any) -> dict:
        """Append ``{"seq", "t", "event", **fields}`` to the journal, flushed and fsynced; returns the record."""
        with self._lock:
            return self._log(event, fields)

    def _log(self, event: str, fields: dict[str, Any]) -> dict:
        if self._fd is None:
            raise ValueError(f"{self.path}: session recorder is closed")
        if not isinstance(event, str) or not event:
            raise ValueError(f"journal: expected an event name, got {event!r}")
        clash = {"seq", "t", "event"} & set(fields)
        if clash:
            raise ValueError(f"journal: field {sorted(clash)[0]!r} is reserved")
        record = {"seq": self._seq, "t": time.time(), "event": event, **ev.jsonable(fields)}
        line = json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n"
        data = line.encode()
        size = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            written = os.write(self._fd, data)
            while written < len(data):  # a short write (signal): finish the line
                written += os.write(self._fd, data[written:])
            os.fsync(self._fd)
        except OSError:
            os.ftruncate(self._fd, size)  # no half line for the next event to follow (full disk)
            raise
        self._seq += 1
        return record

    def record_frame(self, camera: str, frame: DepthFrame) -> int:
        """Append ``frame`` to ``<camera>.db3`` (durable on return); returns its index in that recording."""
        if camera not in CAMERAS:
            raise ValueError(f"record_frame: camera must be one of {', '.join(CAMERAS)}, got {camera!r}")
        with self._lock:
            if self._fd is None:
                raise ValueError(f"{self.path}: session recorder is closed")
            rec = self._recordings.get(camera)
            if rec is None:
                rec = DurableRecording(self.path / f"{camera}.db3", frame.intrinsics, frame.depth_scale_m, frame.serial)
                self._recordings[camera] = rec
            return rec.append(frame)

    def frames_written(self, camera: str) -> int:
        rec = self._recordings.get(camera)
        return rec.frames_written if rec else 0

    def close(self, error: BaseException | str | None = None) -> None:
        """Log ``session_end`` and close the files (idempotent).

        Args:
            error: what ended the session, when an error did (an exception or a one-line message);
                ``session_end`` then carries it as ``error``. None: a clean end.
        """
        with self._lock:
            if self._fd is None:
                return
            fields: dict[str, Any] = {"frames": {c: self.frames_written(c) for c in CAMERAS}}
            if error is not None:
                fields["error"] = error_text(error)
            try:
                self._log(ev.SESSION_END, fields)
            finally:  # a full disk may refuse even this line: the files are closed all the same
                for rec in self._recordings.values():
                    rec.close()
                os.close(self._fd)
                self._fd = None

    def __enter__(self) -> SessionRecorder:
        return self

    def __exit__(self, exc_type: type | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        # An exception ends the session on an error; Ctrl-C (not an Exception) is the operator stopping it.
        self.close(error=exc if isinstance(exc, Exception) else None)


def error_text(error: BaseException | str) -> str:
    """One line saying what ended a session: an OSError as the command line says it (``strerror: filename``),
    another exception with its type (``RuntimeError: driver bug``)."""
    if isinstance(error, str):
        text = error
    elif isinstance(error, OSError) and error.strerror:
        text = f"{error.strerror}: {error.filename}" if error.filename else error.strerror
    else:
        text = f"{type(error).__name__}: {error}"
    return " ".join(text.split())


def session_end_text(ended_cleanly: bool, error: str | None) -> str:
    """How a session ended, in words (``session_end``'s result)."""
    if error:
        return f"ended on an error: {error}"
    return "ended cleanly" if ended_cleanly else "no session_end (still running, or killed)"


def journal_goods(records: list[dict]) -> tuple[Item, ...]:
    """The assortment the session's planner was told (``session_start`` ``goods``; none before 2026-12-12).

    Raises ValueError when ``goods`` is damaged.
    """
    from smartpack.journal.fold import fold  # the fold loads the measurement and the configuration

    state = fold(records)
    damage = next((n for n in state.notes if n.damage and n.event == ev.SESSION_START), None)
    if damage is not None:
        raise ValueError(damage.text)
    return state.goods or ()


class _NonFinite(ValueError):
    """A NaN or infinite number in a journal line (the recorder writes null: it is not strict JSON)."""


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):  # "1e400" parses as inf
        raise _NonFinite(text)
    return value


def _no_constant(text: str) -> float:
    raise _NonFinite(text)


def read_journal(path: str | Path) -> tuple[list[dict], list[str]]:
    """The journal's records up to the first damaged line, and one warning per problem found.

    A torn last line (a kill in the middle of a write) or any later damage ends the readable part;
    nothing after the first bad line is trusted. A NaN or infinite number is damage too: the
    recorder writes null for those, and what is read here goes on into strict JSON (export).
    Raises ValueError for a missing or empty journal.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ValueError(f"{path}: no such journal") from None
    if not data.strip():
        raise ValueError(f"{path}: empty journal")
    records, warnings = [], []
    lines = data.split(b"\n")
    torn_tail = not data.endswith(b"\n")
    if not torn_tail:
        lines = lines[:-1]
    for n, raw in enumerate(lines, start=1):
        problem = ""
        try:
            rec = json.loads(raw.decode("utf-8"), parse_float=_finite, parse_constant=_no_constant)
            if not (isinstance(rec, dict) and isinstance(rec.get("event"), str) and isinstance(rec.get("seq"), int)):
                problem = "not a journal record"
            elif rec["seq"] != len(records):
                problem = f"seq {rec['seq']} where {len(records)} was expected"
        except _NonFinite as exc:
            problem = f"non-finite number {exc} (not strict JSON; the recorder writes null)"
        except (UnicodeDecodeError, json.JSONDecodeError):
            # A torn first line leaves nothing to replay: it is damage as any unreadable first line is, so that
            # a file of random bytes does not pass for a session that ended at once.
            problem = TORN_LINE if torn_tail and n == len(lines) and n > 1 else "not valid JSON"
        if problem:
            rest = len(lines) - n
            more = f"; {rest} later line(s) ignored" if rest else ""
            warnings.append(f"{path}: line {n}: {problem}; using the {len(records)} records before it{more}")
            break
        records.append(rec)
    return records, warnings
