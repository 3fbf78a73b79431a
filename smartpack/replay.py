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
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from smartpack.geometry import DepthFrame
from smartpack.heightmap import HeightMap, build_heightmap
from smartpack.measure import measure_object
from smartpack.planning import get_planner
from smartpack.planning.cost import Item
from smartpack.recording import JOURNAL_FORMAT, TORN_LINE, journal_goods, read_journal, session_end
from smartpack.sources.playback import RecordingError, read_depth_frames, salvage_copy
from smartpack.station import StationConfig, load_config

MEASUREMENT_KEYS = ("w_m", "h_m", "d_m", "phi_rad", "px_m", "py_m")
PLAN_KEYS = ("x_m", "y_m", "yaw_rad", "h_thres_m")
# The cost is the planner's score, not part of the decision: a change of its scale or offset that
# leaves every placement where it was is reported as a note, and --check does not fail on it.
NOTE_KEYS = ("cost",)
# The journal keeps every float exactly (repr round trip), but a float32 height map or point cloud
# computed in another order moves values by nanometres: a decision differs when a position moves
# by more than 1 um, an angle by more than 1 urad (far below a D435's resolution), or a number by
# more than 1e-9 relative.
REL_TOL = 1e-9
ABS_TOL = 1e-6
DEFAULT_SEED = 0  # the Station's planner seed when the plan event names none (smartpack/session.py)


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


class FrameUnavailable(Exception):
    """A frame the journal refers to that the recording does not hold (one-line reason)."""


class DamagedEvent(Exception):
    """A measurement or plan event that lacks what replaying it takes (one-line reason)."""


def _checked_event(rec: dict, frame_key: str, keys: tuple[str, ...]) -> int:
    """The event's frame index, after checking its decision fields are there (numbers or null)."""
    where = f"journal seq {rec['seq']}: {rec['event']}"
    index = rec.get(frame_key)
    # The recorder writes every frame before the event that names it, so -1 (not recorded) never
    # comes from a session recorder either.
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise DamagedEvent(f"{where} {frame_key} must be a frame index (0 or more), got {index!r}")
    for key in keys:
        if key not in rec:
            raise DamagedEvent(f"{where} lacks {key}")
        value = rec[key]
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            raise DamagedEvent(f"{where} {key} must be a number or null, got {value!r}")
    return index


class _Frames:
    """Sequential access to one camera's recording by frame index (restarts to go back)."""

    def __init__(self, path: Path):
        self.path = path
        self._read_path = path
        self._it: Iterator[DepthFrame] | None = None
        self._next = 0
        self._last: tuple[int, DepthFrame] | None = None
        self._tmp: tempfile.TemporaryDirectory | None = None
        self.read_s = 0.0
        self.warnings: list[str] = []

    def _salvage(self, exc: RecordingError) -> bool:
        """Read on from the intact part of a damaged recording; False when nothing can be saved."""
        if self._tmp is not None:
            return False
        self._tmp = tempfile.TemporaryDirectory(prefix="smartpack-salvage-")
        try:
            self._read_path, _ = salvage_copy(self.path, Path(self._tmp.name))
            n = sum(1 for _ in read_depth_frames(self._read_path))
        except RecordingError:
            return False
        if n == 0:
            return False
        self.warnings.append(f"{exc}; replaying the {n} frame(s) before the damage")
        self._it, self._next = None, 0
        return True

    def get(self, index: int) -> DepthFrame:
        if self._last is not None and self._last[0] == index:
            return self._last[1]
        if not self.path.is_file():
            what = "not a file" if self.path.exists() else "missing"
            raise FrameUnavailable(f"{self.path.name}: {what} (the journal refers to its frame {index})")
        t0 = time.perf_counter()
        try:
            while True:
                try:
                    return self._advance(index)
                except RecordingError as exc:
                    if not self._salvage(exc):
                        raise FrameUnavailable(str(exc)) from None
        finally:
            self.read_s += time.perf_counter() - t0

    def _advance(self, index: int) -> DepthFrame:
        if self._it is None or index < self._next:
            self._it, self._next = read_depth_frames(self._read_path), 0
        while self._next <= index:
            try:
                frame = next(self._it)
            except StopIteration:
                damaged = " (the rest is damaged)" if self._read_path != self.path else ""
                raise FrameUnavailable(
                    f"{self.path.name}: ends after {self._next} frames{damaged}; the journal refers to frame {index}"
                ) from None
            self._last = (self._next, frame)
            self._next += 1
        return self._last[1]

    def close(self) -> None:
        if self._it is not None:
            # Read to the end: closing the reader mid-recording stops the pipeline while the player's
            # thread still runs, which crashes the process now and then (SIGSEGV, docs/recordings.md).
            try:
                for _ in self._it:
                    pass
            except RecordingError:
                pass  # the damage was reported where it was met, or lies past what the journal names
            self._it.close()
            self._it = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def check_recordings(session: Path, records: list[dict]) -> list[str]:
    """One warning line per problem with a recording that lacks frames ``records`` refer to (missing, damaged, short).

    Reads each recording up to the last frame the journal names, as ``replay_session`` would.
    """
    warnings = []
    for camera in ("picker", "container"):
        key = f"{camera}_frame"
        indices = [r[key] for r in records if type(r.get(key)) is int and r[key] >= 0]
        if not indices:
            continue
        frames, failed = _Frames(session / f"{camera}.db3"), []
        try:
            frames.get(max(indices))
        except FrameUnavailable as exc:
            failed = [str(exc)]
        finally:
            frames.close()
        warnings += frames.warnings + failed
    return warnings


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

    Args:
        session: the session directory.
        planner: plan with this planner instead of the recorded one (a what-if replay; every plan
            is then likely to differ).

    Raises ValueError for what makes a replay impossible: no journal, an empty journal, no
    station.toml. Everything else (a torn journal, a missing or damaged recording) ends the replay
    at that point with a warning.
    """
    session = Path(session)
    if not session.is_dir():
        raise ValueError(f"{session}: no such session directory")
    t_start = time.perf_counter()
    records, warnings = read_journal(session / "journal.jsonl")
    config = load_session_config(session)
    report = ReplayReport(session, events=len(records), warnings=list(warnings))
    report.ended_cleanly, report.end_error = session_end(records)
    if warnings and TORN_LINE not in warnings[0]:
        report.stopped_at_seq = len(records)  # a damaged line; a torn last line is an event a kill cut short
    header = records[0] if records else {}
    if records and (header["event"] != "journal" or header.get("format") != JOURNAL_FORMAT):
        report.warnings.append(f"{session / 'journal.jsonl'}: line 1 is not a format {JOURNAL_FORMAT} journal "
                               f"header (event {header['event']!r}, format {header.get('format')!r}); nothing replayed")
        report.stopped_at_seq, records = 0, []
    cams = {"picker": _Frames(session / "picker.db3"), "container": _Frames(session / "container.db3")}
    heightmaps: dict[int, HeightMap] = {}
    last_m, item_name = None, ""
    goods = journal_goods(records)
    try:
        for rec in records:
            event, seq, step = rec["event"], rec["seq"], rec.get("step")
            try:
                if event == "item_presented":
                    item_name, last_m = rec.get("name") or "", None
                elif event == "measurement":
                    index = _checked_event(rec, "picker_frame", MEASUREMENT_KEYS)
                    code = rec.get("code")
                    if isinstance(code, bool) or not isinstance(code, int):
                        raise DamagedEvent(f"journal seq {seq}: measurement code must be an integer, got {code!r}")
                    m = measure_object(cams["picker"].get(index), config)
                    report.measurements += 1
                    _compare_measurement(report, rec, m, step)
                    last_m = m
                elif event == "plan":
                    index = _checked_event(rec, "container_frame", (*PLAN_KEYS, *NOTE_KEYS))
                    if not isinstance(rec.get("ok"), bool):
                        raise DamagedEvent(f"journal seq {seq}: plan ok must be true or false, got {rec.get('ok')!r}")
                    if isinstance(rec.get("seed"), bool) or not isinstance(rec.get("seed", DEFAULT_SEED), int):
                        raise DamagedEvent(f"journal seq {seq}: plan seed must be an integer, got {rec.get('seed')!r}")
                    if last_m is None:
                        raise DamagedEvent(f"journal seq {seq}: plan with no measurement of the item before it")
                    if index not in heightmaps:
                        heightmaps = {index: build_heightmap(cams["container"].get(index), config)}
                    _replay_plan(report, rec, heightmaps[index], last_m, item_name, config, planner, step, goods)
            except (FrameUnavailable, DamagedEvent) as exc:
                report.warnings.append(f"{exc}; replayed up to seq {seq - 1}")
                report.stopped_at_seq = seq
                break
    finally:
        for c in cams.values():
            report.warnings[len(warnings):len(warnings)] = c.warnings
            c.close()
    report.frame_read_s = sum(c.read_s for c in cams.values())
    report.replay_s = time.perf_counter() - t_start
    return report


def _compare_measurement(report: ReplayReport, rec: dict, m, step) -> None:
    seq = rec["seq"]
    if rec.get("code") != m.code:
        report.differences.append(Difference(seq, "measurement", step, "code", rec.get("code"), m.code))
        return
    if m.code != 0:
        return
    for key in MEASUREMENT_KEYS:
        if key in rec and not _same(_num(rec[key]), float(getattr(m, key))):
            report.differences.append(Difference(seq, "measurement", step, key, rec[key], float(getattr(m, key))))


def _replay_plan(
    report: ReplayReport, rec: dict, hm: HeightMap, m, item_name: str, config, planner, step, goods=()
) -> None:
    seq = rec["seq"]
    name = planner if planner is not None else rec.get("planner") or config.planning.planner
    report.plans += 1
    if not m:
        report.differences.append(Difference(seq, "plan", step, "measurement", "ok", f"code {m.code}"))
        return
    item = Item.from_measurement(m, item_name)
    seed = rec.get("seed", DEFAULT_SEED)
    t0 = time.perf_counter()
    p = get_planner(name)(hm, item, config.planning, rng=seed, goods=goods)
    decision_s = time.perf_counter() - t0
    report.decisions.append({
        "seq": seq, "step": step, "planner": name,
        "recorded": {k: rec.get(k) for k in ("ok", *PLAN_KEYS, *NOTE_KEYS)},
        "replayed": {"ok": bool(p), **{k: _num(getattr(p, k)) for k in (*PLAN_KEYS, *NOTE_KEYS)}},
        "decision_s": decision_s,
    })
    if bool(rec.get("ok")) != bool(p):
        report.differences.append(Difference(seq, "plan", step, "ok", rec.get("ok"), bool(p)))
        return
    if not p:
        return
    found = [
        Difference(seq, "plan", step, key, rec[key], float(getattr(p, key)))
        for key in (*PLAN_KEYS, *NOTE_KEYS) if key in rec and not _same(_num(rec[key]), float(getattr(p, key)))
    ]
    moved = any(d.key in PLAN_KEYS for d in found)
    # The cost alone is a note; beside a moved placement it is part of the difference.
    report.differences.extend(d for d in found if moved or d.key in PLAN_KEYS)
    report.notes.extend(d for d in found if not moved and d.key in NOTE_KEYS)
