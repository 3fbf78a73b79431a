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
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from smartpack.domain import Item, Placement
from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.heightmap import HeightMap, build_heightmap
from smartpack.journal import schema as ev
from smartpack.journal.fold import SessionState, fold, walk
from smartpack.journal.order_folds import shelf_decided
from smartpack.measure import ObjectMeasurement, measure_object
from smartpack.order_planning import plan_held, plan_take
from smartpack.planning import get_planner
from smartpack.planning.knowledge import session_knowledge
from smartpack.recording import TORN_LINE, read_journal
from smartpack.session_frames import FrameUnavailable, SessionFrames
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
    checks: list[dict] = field(default_factory=list)
    """Per ``placement_checked`` event: the proposal and the pose seen (container frame, SI), as recorded."""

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
            "checks": self.checks,
        }


class DamagedEvent(Exception):
    """An event that lacks what replaying it takes (one-line reason; the fold's ``Note``)."""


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
    decision = None  # the shelf's decision re-made with the last plan, compared with the shelf_decision after it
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
            if state.checked is not None:
                report.checks.append(_check_row(rec["seq"], state))
            if state.measured is not None:
                m = measure_object(cams["picker"].get(state.picker_frame), state.config)
                report.measurements += 1
                replayed[seq] = m
                _compare_measurement(report, rec, state.step, state.measurement, m)
            elif state.planned is not None:
                if state.config is not heightmaps_config:  # a calibration applied: built with the one before
                    heightmaps, heightmaps_config = {}, state.config
                index = state.container_frame
                if index not in heightmaps:
                    heightmaps = {index: build_heightmap(cams["container"].get(index), state.config)}
                decision = _replay_plan(report, rec, state, heightmaps[index], replayed[state.planned.seq], planner)
            elif (decided := shelf_decided(state)) is not None:
                if decision is not None:
                    _compare_decision(report, rec, decided, decision)
                decision = None
        except (FrameUnavailable, DamagedEvent) as exc:
            report.warnings.append(f"{exc}; replayed up to seq {seq - 1}")
            report.stopped_at_seq = seq
            return


def _check_row(seq: int, state: SessionState) -> dict:
    """A placement check as recorded: the plan's pose and the one seen, side by side (SI, null: not seen)."""
    a = state.checked
    pose = ("x_m", "y_m", "yaw_rad")
    return {"seq": seq, "step": state.step, "ok": bool(a.check), "found": a.check.found, "reason": a.check.reason,
            "planned": {k: _num(getattr(a.plan, k)) for k in pose},
            "observed": {k: _num(getattr(a.check, k)) for k in (*pose, "top_m")}}


def _compare_measurement(report: ReplayReport, rec: dict, step: int, recorded: ObjectMeasurement, m) -> None:
    """``m``, re-measured, against ``recorded`` (the fold's reading of ``rec``, at ``step``)."""
    seq, event = rec["seq"], rec["event"]
    if recorded.code != m.code:
        report.differences.append(Difference(seq, event, step, "code", recorded.code, m.code))
        return
    if m.code != 0:
        return
    for key in MEASUREMENT_KEYS:
        was = _num(getattr(recorded, key))
        if not _same(was, float(getattr(m, key))):
            report.differences.append(Difference(seq, event, step, key, was, float(getattr(m, key))))


def _compare_decision(report: ReplayReport, rec: dict, recorded: tuple[str, int | None], d) -> None:
    """The shelf's decision re-made (``ShelfDecision``) against the recorded (action, slot)."""
    seq, event, step = rec["seq"], rec["event"], rec.get("step")
    for key, was, now in (("action", recorded[0], d.action), ("slot", recorded[1], d.slot)):
        if was != now:
            report.differences.append(Difference(seq, event, step, key, was, now))


def _replay_plan(report: ReplayReport, rec: dict, state: SessionState, hm: HeightMap, m, planner: str | None):
    """Plan again for ``m`` (the item re-measured; a shelf item: as it was measured) on ``hm`` and compare with
    the plan the fold read from ``rec``; returns the shelf's decision re-made (None: no shelf)."""
    seq, event, step = rec["seq"], rec["event"], state.step  # the fold's numbering, old journals' too
    attempt = state.planned
    recorded, config = attempt.plan, state.config
    name = planner if planner is not None else recorded.planner or config.planning.planner
    report.plans += 1
    if not m:
        report.differences.append(Difference(seq, event, step, "measurement", "ok", f"code {m.code}"))
        return None
    item = Item.from_measurement(m, state.item_name)
    t0 = time.perf_counter()
    # Told what the live plan was told (the order's goods to come, or the session's knowledge less the
    # items placed and this one), with the shelf as it was.
    knowledge, plan = session_knowledge(state.goods or (), config.planning), get_planner(name)
    if state.order.taking is not None:
        d = plan_take(state, hm, plan, knowledge, attempt.plan_seed)
        p = d.placement if d is not None and d.placement is not None else Placement.none("no take", item)
    else:
        p, d = plan_held(state, hm, item, plan, knowledge, attempt.plan_seed)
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
        return d
    if not p:
        return d
    found = [
        Difference(seq, event, step, key, _num(getattr(recorded, key)), float(getattr(p, key)))
        for key in keys if not _same(_num(getattr(recorded, key)), float(getattr(p, key)))
    ]
    moved = any(d.key in PLAN_KEYS for d in found)
    # The cost alone is a note; beside a moved placement it is part of the difference.
    report.differences.extend(f for f in found if moved or f.key in PLAN_KEYS)
    report.notes.extend(f for f in found if not moved and f.key in NOTE_KEYS)
    return d
