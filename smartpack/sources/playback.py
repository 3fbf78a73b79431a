"""Playback of RealSense recordings (.db3 rosbag2 and the older .bag) as ``DepthFrame``s."""

from __future__ import annotations

import re
import shutil
import sqlite3
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from smartpack.geometry import DepthFrame
from smartpack.realsense_sdk import rs, sdk_message
from smartpack.sources.base import EndOfRecording, SourceError
from smartpack.sources.player import STALL_TIMEOUT_S, RecordedDepth, RecordingError
from smartpack.sources.realsense import StationCameras


def check_recording_file(path: Path) -> None:
    """RecordingError unless ``path`` is a non-empty .db3 or .bag file."""
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if not path.is_file():
        raise RecordingError(f"{path}: not a file")
    if path.suffix not in (".db3", ".bag"):
        raise RecordingError(f"{path}: expected a RealSense recording (.db3 or .bag), got '{path.suffix}'")
    if path.stat().st_size == 0:
        raise RecordingError(f"{path}: empty file")


def load_recording(context, path: Path, shown: Path | None = None):
    """The recording ``path`` loaded into ``context`` as a playback device, listed like a connected
    camera while the returned handle lives; RecordingError (naming ``shown``, default ``path``) when
    the SDK cannot read it."""
    try:
        return context.load_device(str(path))
    except RuntimeError as exc:
        raise RecordingError(f"{shown or path}: not a readable RealSense recording ({sdk_message(exc)})") from None


def hot_journal(path: Path) -> Path | None:
    """The SQLite rollback journal a kill left beside a .db3 in the middle of an append, if any."""
    journal = path.with_name(path.name + "-journal")
    return journal if journal.is_file() and journal.stat().st_size > 0 else None


def recover_copy(path: Path, directory: Path) -> Path:
    """A copy of ``path`` in ``directory`` with the interrupted append rolled back.

    The SDK opens recordings read-only and cannot roll back a hot journal ("attempt to write a
    readonly database"); the recording itself is left as it is.
    """
    journal = hot_journal(path)
    copy = directory / path.name
    shutil.copyfile(path, copy)
    if journal is not None:
        shutil.copyfile(journal, directory / journal.name)
    try:
        with sqlite3.connect(copy) as db:  # the first read rolls the hot journal back
            db.execute("select count(*) from sqlite_master").fetchone()
        db.close()
    except sqlite3.DatabaseError as exc:
        raise RecordingError(f"{path}: interrupted append cannot be rolled back ({exc})") from None
    return copy


@contextmanager
def readable(path: Path) -> Iterator[Path]:
    """``path``, or a rolled-back copy of it while it has a hot journal."""
    if hot_journal(path) is None:
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="smartpack-recovered-") as d:
        yield recover_copy(path, Path(d))


def read_depth_frames(path: str | Path) -> Iterator[DepthFrame]:
    """Yield every depth frame of a recording in order, with its stream's intrinsics and serial.

    A recording whose last append was interrupted by a kill (a hot journal beside it) is read as
    it was before that append. Raises RecordingError for a missing, empty, damaged or foreign file,
    or one with no depth stream.
    """
    path = Path(path)
    check_recording_file(path)
    with readable(path) as p:
        yield from _read_depth_frames(p, path)


def _read_depth_frames(path: Path, shown: Path) -> Iterator[DepthFrame]:
    ctx = rs().context()  # lists the loaded recording while it plays
    reader = RecordedDepth(load_recording(ctx, path, shown), str(shown))
    try:
        while True:
            try:
                frame = reader.frame()
            except EndOfRecording:
                return
            except SourceError as exc:  # the player stalled
                raise RecordingError(str(exc)) from None
            yield frame
    finally:
        reader.close()


class PlaybackSource:
    """The station's two cameras played back from one recording each (.db3 or .bag), non-real-time.

    Each recording is loaded into an ``rs.context`` and read frame by frame, none lost
    (``sources.player.RecordedDepth``); the two play as the station's cameras (``StationCameras``,
    as the live D435s do). A configured serial (station.toml
    ``picker_camera.serial``, ``container_camera.serial``) must match the recording's; an empty one
    takes whatever camera the recording holds. Every call returns the next recorded frame; the end
    of a recording raises EndOfRecording (a SourceError).
    """

    name = "playback"

    def __init__(self, config, picker: str | Path, container: str | Path, timeout_s: float | None = None,
                 goods: tuple = ()):
        self.goods = tuple(goods)  # the assortment, when known (the recorded session's: ``open_source``)
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._devices = {}  # by role; a loaded device stays listed only while its handle lives
        lib = rs()
        ctx = lib.context()
        serials: dict[str, str] = {}
        paths = {"picker": Path(picker), "container": Path(container)}
        if paths["picker"].resolve() == paths["container"].resolve():
            raise RecordingError(f"{paths['picker']}: the same recording for both cameras")
        try:
            for role, path in paths.items():
                check_recording_file(path)
                if hot_journal(path) is not None:
                    if self._tmp is None:
                        self._tmp = tempfile.TemporaryDirectory(prefix="smartpack-recovered-")
                    sub = Path(self._tmp.name) / role
                    sub.mkdir()
                    path = recover_copy(path, sub)
                device = load_recording(ctx, path, shown=paths[role])
                self._devices[role] = device
                has_serial = device.supports(lib.camera_info.serial_number)
                serial = device.get_info(lib.camera_info.serial_number) if has_serial else ""
                wanted = (config.picker_camera if role == "picker" else config.container_camera).serial
                if wanted and serial != wanted:
                    raise RecordingError(
                        f"{paths[role]}: recorded camera {serial or '(no serial)'} is not the {role} camera of the "
                        f"configuration ({role}_camera.serial = {wanted})"
                    )
                other = "container" if role == "picker" else "picker"
                if not wanted and serial == config.camera_serial(other):  # a configured serial is checked above
                    raise RecordingError(
                        f"{paths[role]}: holds the {other} camera's frames (serial {serial}), not the {role} "
                        "camera's: are the picker and container recordings swapped?"
                    )
                serials[role] = serial
            if serials["picker"] == serials["container"]:
                raise RecordingError(
                    f"{paths['picker']} and {paths['container']}: both hold camera {serials['picker']}; the picker "
                    "and container recordings must come from two cameras"
                )
            timeout_s = STALL_TIMEOUT_S if timeout_s is None else timeout_s

            def open_camera(role: str) -> RecordedDepth:
                intr = getattr(config, f"{role}_camera").intrinsics
                size_px = (intr.width, intr.height)
                return RecordedDepth(self._devices[role], f"{role} recording {paths[role]}", size_px, timeout_s)

            self._cameras = StationCameras("playback", open_camera)
            self._context = ctx  # lists the loaded recordings
        except BaseException:
            self.close()
            raise
        self.paths = paths
        # A recorded session's recordings hold only the frames its decisions were made on, each for
        # its decision: the live view must not take one. Other recordings (a continuous stream, as
        # rs-record writes) play as a live camera would: the view shows them, the station decides
        # on the frame that follows.
        self.streams = not any((p.parent / "journal.jsonl").is_file() for p in paths.values())

    def picker_frame(self) -> DepthFrame:
        return self._cameras.picker_frame()

    def preview_frame(self, camera: str) -> DepthFrame | None:
        """For the live view: the next frame of a continuous recording (``StationCameras.preview_frame``);
        None for a recorded session's (see ``streams``)."""
        return self._cameras.preview_frame(camera) if self.streams else None

    def container_frame(self) -> DepthFrame:
        return self._cameras.container_frame()

    def close(self) -> None:
        cams = getattr(self, "_cameras", None)
        if cams is not None:
            cams.close()
        self._devices = {}
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def salvage_copy(path: Path, directory: Path) -> tuple[Path, int]:
    """A new recording in ``directory`` with the frames of a damaged ``path`` up to its first damage.

    For a truncated or partly overwritten .db3: the SQLite header is made to agree with the file's
    length, then the messages are copied in order until the first one that cannot be read, and the
    copy is cut after the last complete frame. Returns the copy and the number of message rows
    kept; RecordingError when not even the device description can be read.
    """
    import struct

    src = directory / f"{path.stem}.damaged.db3"
    shutil.copyfile(path, src)
    try:
        with open(src, "r+b") as f:
            header = f.read(100)
            if len(header) < 100 or not header.startswith(b"SQLite format 3\x00"):
                raise RecordingError(f"{path}: not an SQLite file, nothing to salvage")
            page = struct.unpack(">H", header[16:18])[0]
            page = 65536 if page == 1 else page
            pages = src.stat().st_size // page
            f.truncate(pages * page)
            f.seek(28)
            f.write(struct.pack(">I", pages))  # the size in the header must not exceed the file
        out = directory / path.name
        db = sqlite3.connect(src)
        try:
            schema = db.execute("select sql from sqlite_master where sql is not null order by rowid").fetchall()
            topics = db.execute("select * from topics").fetchall()
            frame_topics = {tid for tid, name, *_ in topics if re.search(r"/image/", name)}
            last_info = {tid for tid, name, *_ in topics if name.endswith("/image/camera_info")}
        except sqlite3.DatabaseError as exc:
            raise RecordingError(f"{path}: damaged beyond salvage ({exc})") from None
        rows = []
        while True:  # the recorders number messages 1, 2, 3, ...: read each until the first lost one
            try:
                row = db.execute("select * from messages where id = ?", (len(rows) + 1,)).fetchone()
            except sqlite3.DatabaseError:
                break
            if row is None:
                break
            rows.append(row)
        db.close()
        # Cut after the last complete frame (its camera_info message comes last).
        cut = max((k + 1 for k, r in enumerate(rows) if r[1] in last_info), default=0)
        rows = [r for k, r in enumerate(rows) if k < cut or r[1] not in frame_topics]
        out.unlink(missing_ok=True)
        new = sqlite3.connect(out)
        with new:
            for (sql,) in schema:
                new.execute(sql)
            new.executemany(f"insert into topics values ({','.join('?' * len(topics[0]))})", topics)
            new.executemany("insert into messages values (?, ?, ?, ?)", rows)
        new.close()
    except (OSError, IndexError) as exc:
        raise RecordingError(f"{path}: damaged beyond salvage ({exc})") from None
    finally:
        src.unlink(missing_ok=True)
    return out, len(rows)
