"""Replay of a recorded session: measurement and planning re-run on the recorded frames.

A session directory (docs/recordings.md) holds the journal, the frames every decision used
(picker.db3, container.db3) and the configuration in force (station.toml). ``replay_session``
reads the journal up to its first damaged line, re-runs Algorithm 1 on each ``measurement``
event's picker frame and the planner on each ``plan`` event's container frame, and lists every
decision that comes out differently. A damaged session replays as far as it is intact; what
stopped it is a warning, not an exception.
"""

from __future__ import annotations

import math
import tempfile
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from smartpack.domain import Item
from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.heightmap import HeightMap, build_heightmap
from smartpack.journal import schema as ev
from smartpack.journal.fold import SessionState, fold, walk
from smartpack.measure import ObjectMeasurement, measure_object
from smartpack.planning import get_planner
from smartpack.recording import TORN_LINE, read_journal
from smartpack.sources.playback import RecordingError, read_depth_frames, salvage_copy
from smartpack.station import StationConfig, load_config

MEASUREMENT_KEYS = ev.DECISION_MEASUREMENT_KEYS
PLAN_KEYS = ev.DECISION_PLAN_KEYS
# The cost is the planner's score, not part of the decision: a change of its scale or offset that
# leaves every placement where it was is reported as a note, and --check does not fail on it.
NOTE_KEYS = ev.SCORE_KEYS
# The journal keeps every float exactly (repr round trip), but a float32 height map or point cloud
# computed in another order moves values by nanometres: a decision differs when a position moves
# by more than 1 um, an angle by more than 1 urad (far below a D435's resolution), or a number by
# more than 1e-9 relative.
REL_TOL = 1e-9
ABS_TOL = 1e-6


@dataclass(frozen=True)
class Difference:
    """One decision that came out differently on replay."""

    seq: int
    event: str
    step: int | None
    key: str
    recorded: Any
    replayed: Any

    def __str__(self) -> str:
        step = f" (step {self.step})" if self.step is not None else ""
        return f"seq {self.seq} {self.event}{step}: {self.key} recorded {self.recorded!r}, replayed {self.replayed!r}"


@dataclass
class ReplayReport:
    session: Path
    events: int = 0
    """Journal records read (up to the first damaged line)."""
    measurements: int = 0
    plans: int = 0
    differences: list[Difference] = field(default_factory=list)
    notes: list[Difference] = field(default_factory=list)
    """Changes that leave the decisions as recorded (the plan's cost)."""
    warnings: list[str] = field(default_factory=list)
    stopped_at_seq: int | None = None
    """The first event that could not be replayed (a damaged journal line, no journal header, a missing or
    unreadable frame); None when every event was replayed."""
    ended_cleanly: bool = False
    """The journal ends with ``session_end`` and that names no error (the recorder was closed, not killed)."""
    end_error: str | None = None
    """What ended the session when an error did (``session_end``'s ``error``)."""
    replay_s: float = 0.0
    frame_read_s: float = 0.0
    decisions: list[dict] = field(default_factory=list)
    """Per plan event: the recorded and replayed placement, for review."""

    @property
    def intact(self) -> bool:
        return not self.warnings

    @property
    def complete(self) -> bool:
        """Every recorded decision was replayed (a check that stopped early has not checked the rest)."""
        return self.stopped_at_seq is None

    def to_dict(self) -> dict:
        return {
            "session": str(self.session), "events": self.events, "measurements": self.measurements,
            "plans": self.plans, "differences": [str(d) for d in self.differences],
            "notes": [str(d) for d in self.notes], "warnings": self.warnings,
            "stopped_at_seq": self.stopped_at_seq, "ended_cleanly": self.ended_cleanly,
            "end_error": self.end_error,
            "replay_s": round(self.replay_s, 4), "frame_read_s": round(self.frame_read_s, 4),
        }


class DamagedEvent(Exception):
    """An event that lacks what replaying it takes (one-line reason; the fold's ``Note``)."""


class FrameUnavailable(Exception):
    """A frame the journal names that the recording does not hold (one-line reason)."""


class SessionFrames:
    """One camera's recording of a session (``picker.db3`` or ``container.db3``), read by frame index.

    Replay and review both read a session's frames through this. Frames are read in order as they are
    asked for; a damaged recording is read on from a salvaged copy of its intact part (one line in
    ``warnings``). A frame the recording lacks (a missing, empty, damaged or short file) raises
    ``FrameUnavailable``, worded the same for every reader: ``"<file>: <what it holds>; the journal
    names frame N"``.

    Args:
        path: the recording.
        keep: keep every frame read, zlib-compressed in memory (z16 depth packs ~5x), so going back
            reads nothing again (review); otherwise only the last frame is kept and going back
            restarts the reader (replay).
    """

    def __init__(self, path: Path, keep: bool = False):
        self.path = path
        self.keep = keep
        self.read_s = 0.0
        self.warnings: list[str] = []
        self._read_path = path
        self._it: Iterator[DepthFrame] | None = None
        self._next = 0
        self._last: tuple[int, DepthFrame] | None = None
        self._packed: dict[int, tuple] = {}  # index -> (zlib bytes, intrinsics, depth scale, timestamp, serial, number)
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._held: int | None = None  # frames the recording holds, once its end (or its damage) is met
        self._holds = ""  # what it holds then, for the message
        self._found_lacking = False
        self._first: DepthFrame | None = None

    def first(self) -> DepthFrame | None:
        """The recording's first frame, None when it has none (the reason is ``get``'s to give)."""
        if self._first is None:
            try:
                self.get(0)
            except FrameUnavailable:
                pass
        return self._first

    @property
    def last(self) -> DepthFrame | None:
        """The last frame read; after ``close``, the recording's last readable frame."""
        return None if self._last is None else self._last[1]

    def get(self, index: int) -> DepthFrame:
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise FrameUnavailable(f"{self.path.name}: the journal names frame {index!r}, which is no frame index")
        if self._last is not None and self._last[0] == index:
            return self._last[1]
        if index in self._packed:
            data, K, scale, ts, serial, number = self._packed[index]
            raw = np.frombuffer(zlib.decompress(data), np.uint16).reshape(K.height, K.width)
            return DepthFrame(raw, K, scale, ts, serial, number)
        if self._held is None and not self.path.is_file():
            self._held, self._holds = 0, "not a file" if self.path.exists() else "missing"
        if self._held is not None and index >= self._held:
            raise FrameUnavailable(self._lacks(index))
        t0 = time.perf_counter()
        try:
            while True:
                try:
                    return self._advance(index)
                except RecordingError as exc:
                    if not self._salvage(exc):
                        self._it = None  # the reader ended with the error
                        after = f" after {self._next} frame(s)" if self._next else ""
                        self._held, self._holds = self._next, self._reason(exc) + after
                        raise FrameUnavailable(self._lacks(index)) from None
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

    def _lacks(self, index: int) -> str:
        return f"{self.path.name}: {self._holds}; the journal names frame {index}"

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

    def _advance(self, index: int) -> DepthFrame:
        if self._it is None or index < self._next:
            self._drain()
            self._it, self._next = read_depth_frames(self._read_path), 0
        while self._next <= index:
            try:
                frame = next(self._it)
            except StopIteration:
                self._it = None
                damaged = " before the damage" if self._read_path != self.path else ""
                self._held, self._holds = self._next, f"holds {self._next} frame(s){damaged}"
                raise FrameUnavailable(self._lacks(index)) from None
            if self.keep:
                meta = (frame.intrinsics, frame.depth_scale_m, frame.timestamp_s, frame.serial, frame.frame_number)
                self._packed[self._next] = (zlib.compress(frame.depth_raw.tobytes(), 1), *meta)
            if self._next == 0:
                self._first = frame
            self._last = (self._next, frame)
            self._next += 1
        return self._last[1]

    def _drain(self) -> None:
        if self._it is None:
            return
        # Read to the end: closing the reader mid-recording stops the pipeline while the player's
        # thread still runs, which crashes the process now and then (SIGSEGV, docs/recordings.md).
        try:
            for frame in self._it:
                self._last = (self._next, frame)
                self._next += 1
        except RecordingError:
            pass  # the damage was reported where it was met, or lies past what the journal names
        self._it.close()
        self._it = None

    def close(self) -> None:
        self._drain()
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def _same_intrinsics(a: Intrinsics, b: Intrinsics) -> bool:
    return (a.width, a.height) == (b.width, b.height) and all(
        math.isclose(getattr(a, k), getattr(b, k), rel_tol=0.0, abs_tol=1e-3) for k in ("fx", "fy", "ppx", "ppy"))


def recorded_role(frame: DepthFrame, config: StationConfig) -> str | None:
    """The station camera ("picker", "container") that took ``frame``, None when nothing tells.

    A camera is known by its serial (station.toml's ``<role>_camera.serial``, or the simulator's
    ``SIM_SERIALS`` where that is empty) and, where station.toml gives the two cameras different
    image sizes or intrinsics, by those. Evidence for both cameras tells nothing.
    """
    cameras = {"picker": config.picker_camera, "container": config.container_camera}
    roles = {role for role in cameras if frame.serial == config.camera_serial(role)}
    K = {role: cam.intrinsics.to_intrinsics() for role, cam in cameras.items()}
    if not _same_intrinsics(K["picker"], K["container"]):
        roles |= {role for role in cameras if _same_intrinsics(frame.intrinsics, K[role])}
    return roles.pop() if len(roles) == 1 else None


def roles_warning(config: StationConfig, picker: DepthFrame | None, container: DepthFrame | None) -> str:
    """One line naming both recordings when they do not hold their own cameras' frames (swapped by hand?),
    else "". ``picker``, ``container``: the first frame of picker.db3 and container.db3 (None: no frame)."""
    frames = {"picker": picker, "container": container}
    held = {file: None if f is None else recorded_role(f, config) for file, f in frames.items()}
    if held["picker"] != "container" and held["container"] != "picker":
        return ""

    def holds(file: str) -> str:
        frame, role = frames[file], held[file]
        if frame is None:
            return "no frame"
        camera = f"serial {frame.serial or '(none)'}, {frame.intrinsics.width}x{frame.intrinsics.height}"
        return f"the {role} camera's frames ({camera})" if role else f"frames of another camera ({camera})"

    what = "are swapped" if held == {"picker": "container", "container": "picker"} else "do not match their cameras"
    return (f"picker.db3 and container.db3 {what}: picker.db3 holds {holds('picker')}, container.db3 holds "
            f"{holds('container')}; each file must hold its own camera's frames (copied by hand?)")


def check_recordings(
    session: Path, records: list[dict], config: StationConfig
) -> tuple[list[str], dict[str, DepthFrame | None]]:
    """One warning line per problem with a recording that lacks frames ``records`` name (missing, damaged, short),
    or that holds the other camera's frames (``roles_warning``), and each camera's last readable frame (None where
    the journal names none of its frames, or none could be read).

    Reads each recording once: up to the last frame the journal names, as ``replay_session`` would,
    and on to its end.
    """
    warnings, first, last = [], {}, {}
    final = fold(records, config)  # frames are recorded in order: the last one named is the latest
    named = {"picker": final.picker_frame, "container": final.container_frame}
    for camera in ("picker", "container"):
        frames = SessionFrames(session / f"{camera}.db3")
        try:
            first[camera] = frames.first()
            frames.find(named[camera])
        finally:
            frames.close()
        warnings += frames.warnings
        last[camera] = frames.last
    swapped = roles_warning(config, first["picker"], first["container"])
    return ([swapped] if swapped else []) + warnings, last


def _same(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, int | float) and isinstance(b, int | float):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return math.isclose(a, b, rel_tol=REL_TOL, abs_tol=ABS_TOL)
    return a == b


def _num(value: Any) -> float | None:
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else float(value)


def load_session_config(session: Path) -> StationConfig:
    toml = session / "station.toml"
    if not toml.exists():
        raise ValueError(f"{session}: no station.toml (not a session directory, or recorded without one)")
    return load_config(toml)


def replay_session(session: str | Path, planner: str | None = None) -> ReplayReport:
    """Re-run every recorded decision of ``session`` (a session directory) and compare.

    The journal is read through its fold (``smartpack.journal.fold``): each ``measurement`` and
    ``plan`` event is re-run on the frame, with the configuration, item and assortment the fold
    holds at that event, and compared with what the fold read from it.

    Args:
        session: the session directory.
        planner: plan with this planner instead of the recorded one (a what-if replay; every plan
            is then likely to differ).

    Raises ValueError for what makes a replay impossible: no journal, an empty journal, no
    station.toml. Everything else (a torn journal, a damaged event, a missing or damaged recording)
    ends the replay at that point with a warning.
    """
    session = Path(session)
    if not session.is_dir():
        raise ValueError(f"{session}: no such session directory")
    t_start = time.perf_counter()
    records, warnings = read_journal(session / "journal.jsonl")
    config = load_session_config(session)
    report = ReplayReport(session, events=len(records), warnings=list(warnings))
    final = fold(records, config)
    report.ended_cleanly, report.end_error = final.ended_cleanly, final.end_error
    if warnings and TORN_LINE not in warnings[0]:
        report.stopped_at_seq = len(records)  # a damaged line; a torn last line is an event a kill cut short
    cams = {"picker": SessionFrames(session / "picker.db3"), "container": SessionFrames(session / "container.db3")}
    try:
        first_decision = final.attempts[0].seq if final.attempts else None
        swapped = "" if first_decision is None else roles_warning(config, cams["picker"].first(),
                                                                   cams["container"].first())
        if swapped:  # every decision would be re-run on the other camera's frames
            report.warnings.append(f"{swapped}; nothing replayed")
            report.stopped_at_seq, records = first_decision, []
        _replay_decisions(report, session, records, config, cams, planner)
    finally:
        for c in cams.values():
            report.warnings[len(warnings):len(warnings)] = c.warnings
            c.close()
    report.frame_read_s = sum(c.read_s for c in cams.values())
    report.replay_s = time.perf_counter() - t_start
    return report


def _replay_decisions(report: ReplayReport, session: Path, records: list[dict], config: StationConfig,
                      cams: dict[str, SessionFrames], planner: str | None) -> None:
    heightmaps: dict[int, HeightMap] = {}
    heightmaps_config = config
    replayed: dict[int, Any] = {}  # measurement seq -> the measurement re-run on its frame
    notes = 0
    for rec, state in walk(records, config):
        seq = rec["seq"]
        damage = next((n for n in state.notes[notes:] if n.damage), None)
        notes = len(state.notes)
        if damage is not None and rec is records[0]:  # the fold reads nothing of a journal without its header
            report.warnings.append(f"{session / 'journal.jsonl'}: {damage}; nothing replayed")
            report.stopped_at_seq = 0
            return
        try:
            if damage is not None:  # what it should have set, every decision after it would be re-run without
                raise DamagedEvent(str(damage))
            if state.measured is not None:
                m = measure_object(cams["picker"].get(state.picker_frame), state.config)
                report.measurements += 1
                replayed[seq] = m
                _compare_measurement(report, rec, state.measurement, m)
            elif state.planned is not None:
                if state.config is not heightmaps_config:  # a calibration applied: built with the one before
                    heightmaps, heightmaps_config = {}, state.config
                index = state.container_frame
                if index not in heightmaps:
                    heightmaps = {index: build_heightmap(cams["container"].get(index), state.config)}
                _replay_plan(report, rec, state, heightmaps[index], replayed[state.planned.seq], planner)
        except (FrameUnavailable, DamagedEvent) as exc:
            report.warnings.append(f"{exc}; replayed up to seq {seq - 1}")
            report.stopped_at_seq = seq
            return


def _compare_measurement(report: ReplayReport, rec: dict, recorded: ObjectMeasurement, m) -> None:
    """``m``, re-measured, against ``recorded`` (the fold's reading of ``rec``)."""
    seq, event, step = rec["seq"], rec["event"], rec.get("step")
    if recorded.code != m.code:
        report.differences.append(Difference(seq, event, step, "code", recorded.code, m.code))
        return
    if m.code != 0:
        return
    for key in MEASUREMENT_KEYS:
        was = _num(getattr(recorded, key))
        if not _same(was, float(getattr(m, key))):
            report.differences.append(Difference(seq, event, step, key, was, float(getattr(m, key))))


def _replay_plan(report: ReplayReport, rec: dict, state: SessionState, hm: HeightMap, m, planner: str | None) -> None:
    """Plan again for ``m`` (the item re-measured) on ``hm`` and compare with the plan the fold read from ``rec``."""
    seq, event, step = rec["seq"], rec["event"], rec.get("step")
    attempt = state.planned
    recorded, config = attempt.plan, state.config
    name = planner if planner is not None else recorded.planner or config.planning.planner
    report.plans += 1
    if not m:
        report.differences.append(Difference(seq, event, step, "measurement", "ok", f"code {m.code}"))
        return
    item = Item.from_measurement(m, state.item_name)
    t0 = time.perf_counter()
    p = get_planner(name)(hm, item, config.planning, rng=attempt.plan_seed, goods=state.goods or ())
    decision_s = time.perf_counter() - t0
    keys = (*PLAN_KEYS, *NOTE_KEYS)
    report.decisions.append({
        "seq": seq, "step": step, "planner": name,
        "recorded": {"ok": bool(recorded), **{k: _num(getattr(recorded, k)) for k in keys}},
        "replayed": {"ok": bool(p), **{k: _num(getattr(p, k)) for k in keys}},
        "decision_s": decision_s,
    })
    if bool(recorded) != bool(p):
        report.differences.append(Difference(seq, event, step, "ok", bool(recorded), bool(p)))
        return
    if not p:
        return
    found = [
        Difference(seq, event, step, key, _num(getattr(recorded, key)), float(getattr(p, key)))
        for key in keys if not _same(_num(getattr(recorded, key)), float(getattr(p, key)))
    ]
    moved = any(d.key in PLAN_KEYS for d in found)
    # The cost alone is a note; beside a moved placement it is part of the difference.
    report.differences.extend(d for d in found if moved or d.key in PLAN_KEYS)
    report.notes.extend(d for d in found if not moved and d.key in NOTE_KEYS)
