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

from smartpack.domain import Item
from smartpack.geometry import DepthFrame, Intrinsics
from smartpack.heightmap import HeightMap, build_heightmap
from smartpack.measure import measure_object
from smartpack.planning import get_planner
from smartpack.recording import JOURNAL_FORMAT, TORN_LINE, journal_goods, read_journal, session_end
from smartpack.session_frames import FrameUnavailable, SessionFrames
from smartpack.station import StationConfig, load_config, loads_config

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


def _same_intrinsics(a: Intrinsics, b: Intrinsics) -> bool:
    return (a.width, a.height) == (b.width, b.height) and all(
        math.isclose(getattr(a, k), getattr(b, k), rel_tol=0.0, abs_tol=1e-3) for k in ("fx", "fy", "ppx", "ppy"))


def reconfigured(rec: dict) -> StationConfig:
    """The configuration a ``reconfigure`` event put in force; ValueError naming the event when it is damaged."""
    return loads_config(str(rec.get("station_toml") or ""), f"journal seq {rec.get('seq')}: reconfigure")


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
    for camera in ("picker", "container"):
        key = f"{camera}_frame"
        indices = [r[key] for r in records if type(r.get(key)) is int and r[key] >= 0]
        frames = SessionFrames(session / f"{camera}.db3")
        try:
            first[camera] = frames.first()
            if indices:
                frames.find(max(indices))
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
    cams = {"picker": SessionFrames(session / "picker.db3"), "container": SessionFrames(session / "container.db3")}
    heightmaps: dict[int, HeightMap] = {}
    last_m, item_name = None, ""
    goods = journal_goods(records)
    try:
        decisions = [r["seq"] for r in records if r["event"] in ("measurement", "plan")]
        swapped = roles_warning(config, cams["picker"].first(), cams["container"].first()) if decisions else ""
        if swapped:  # every decision would be re-run on the other camera's frames
            report.warnings.append(f"{swapped}; nothing replayed")
            report.stopped_at_seq, records = decisions[0], []
        for rec in records:
            event, seq, step = rec["event"], rec["seq"], rec.get("step")
            try:
                if event == "item_presented":
                    item_name, last_m = rec.get("name") or "", None
                elif event == "reconfigure":  # a calibration applied mid-session: the decisions after it used it
                    try:
                        config = reconfigured(rec)
                    except ValueError as exc:
                        raise DamagedEvent(str(exc)) from None
                    heightmaps = {}  # built with the configuration before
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
