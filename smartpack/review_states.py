"""A recorded session as a sequence of ``StationState`` snapshots, one per decision, as recorded.

Pure library code (no UI): ``app.review`` draws these snapshots with the same view as the live
dashboard. Every value shown comes from the journal (measurements, plans, confirmations, timings)
or from the recorded frames (clouds; the height map is rebuilt from the recorded container frame
with the recorded configuration). A damaged session is read as far as it is intact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from smartpack.domain import Item, Placement
from smartpack.heightmap import build_heightmap
from smartpack.measure import ObjectMeasurement
from smartpack.recording import journal_goods, read_journal, resolve_session, session_end, session_end_text
from smartpack.replay import SessionFrames, reconfigured, roles_warning
from smartpack.session import AWAIT_ITEM, NO_PLACEMENT, PLANNED, PlacedItem, StationState, StepRecord
from smartpack.station import StationConfig, load_config

_MEASUREMENT_KEYS = ("w_m", "h_m", "d_m", "phi_rad", "px_m", "py_m", "center_x_m", "center_y_m", "z_bottom_m")
_PLAN_KEYS = ("x_m", "y_m", "yaw_rad", "h_thres_m", "cost", "w_m", "h_m", "d_m")


def _f(rec: dict, key: str) -> float:
    v = rec.get(key)
    return math.nan if v is None else float(v)


@dataclass
class RecordedSession:
    """A session read back for review."""

    path: Path
    config: StationConfig
    states: list[StationState] = field(default_factory=list)
    """One snapshot per decision (each plan, and each measurement that failed)."""
    seqs: list[int] = field(default_factory=list)
    """The journal ``seq`` of the event each snapshot shows."""
    warnings: list[str] = field(default_factory=list)
    planner: str = ""
    """The planner the session ran (``session_start``); empty if not recorded."""
    goods: tuple[Item, ...] | None = None
    """The assortment the planner was told; None if not recorded (sessions before 2026-12-12)."""
    ended: str = ""
    """How the session ended, in words (``recording.session_end_text``): cleanly, on an error, or killed."""


def load_session(spec: str | Path, root: str | Path = "recordings") -> RecordedSession:
    """Read a session directory (or a name under ``root``) into review snapshots.

    Raises ValueError for a session that cannot be read at all (no directory, no journal, no
    configuration); damage after the start is a warning and the snapshots stop there.
    """
    path = resolve_session(spec, root)
    records, warnings = read_journal(path / "journal.jsonl")  # first: a folder that is no session has none
    config = load_config(path / "station.toml")
    session = RecordedSession(path, config, warnings=list(warnings), ended=session_end_text(*session_end(records)))
    start = next((r for r in records if r.get("event") == "session_start"), {})
    session.planner = str(start.get("planner") or "")
    if "goods" in start:
        try:
            session.goods = journal_goods(records)
        except ValueError as exc:
            session.warnings.append(str(exc))
    picker = SessionFrames(path / "picker.db3", keep=True)
    container = SessionFrames(path / "container.db3", keep=True)
    swapped = roles_warning(config, picker.first(), container.first())
    if swapped:  # shown as recorded, but the views are of the other camera
        session.warnings.append(swapped)
    volume = math.prod(config.container.inner_size_m)

    step, n_container, name = 0, 1, ""
    placed: list[PlacedItem] = []
    history: list[StepRecord] = []
    measurement: ObjectMeasurement | None = None
    picker_index: int | None = None
    container_index: int | None = None
    last_plan: Placement | None = None
    heightmaps: dict[int, object] = {}
    message = ""

    def heightmap(index: int | None):
        if index is None:
            return None
        if index not in heightmaps:
            frame = container.find(index)
            heightmaps[index] = build_heightmap(frame, config) if frame is not None else None
        return heightmaps[index]

    def snapshot(seq: int, phase: str, placement: Placement | None, text: str) -> None:
        occupancy = sum(p.volume_m3 for p in placed) / volume
        session.states.append(StationState(
            version=len(session.states), step=step, container=n_container, phase=phase, message=text,
            item_name=name, picker_frame=picker.find(picker_index), container_frame=container.find(container_index),
            measurement=measurement, heightmap=heightmap(container_index), placement=placement,
            placed=tuple(placed), history=tuple(history), occupancy=occupancy, session_path=str(path),
        ))
        session.seqs.append(seq)

    try:
        for rec in records:
            event, seq = rec["event"], rec["seq"]
            if event == "item_presented":
                name = rec.get("name") or ""
            elif event == "container_capture":
                container_index = rec.get("container_frame")
            elif event == "measurement":
                picker_index = rec.get("picker_frame")
                kwargs = {k: _f(rec, k) for k in _MEASUREMENT_KEYS}
                if math.isnan(kwargs["z_bottom_m"]) and not math.isnan(kwargs["d_m"]):
                    # Journals before z_bottom_m was recorded: the object hung straight below the picker.
                    kwargs["z_bottom_m"] = config.picker.z_picker_m - kwargs["d_m"]
                measurement = ObjectMeasurement(code=int(rec.get("code", 0)), reason=rec.get("reason") or "",
                                                round=bool(rec.get("round", False)), **kwargs)
                if not measurement:
                    snapshot(seq, AWAIT_ITEM, None, f"measurement {measurement.code}: {measurement.reason}")
            elif event == "plan":
                if rec.get("container_frame") is not None:
                    container_index = rec["container_frame"]
                kwargs = {k: _f(rec, k) for k in _PLAN_KEYS}
                last_plan = Placement(reason="" if rec.get("ok") else (rec.get("reason") or "no placement"),
                                      decision_s=_f(rec, "decision_s"), planner=rec.get("planner") or "", **kwargs)
                outcome = message or ("planned" if last_plan else f"no feasible placement: {last_plan.reason}")
                snapshot(seq, PLANNED if last_plan else NO_PLACEMENT, last_plan, outcome)
                message = ""
            elif event == "confirm" and last_plan:
                p = last_plan
                placed.append(PlacedItem(step, name, p.w_m, p.h_m, p.d_m, p.x_m, p.y_m, p.h_thres_m, p.yaw_rad))
                history.append(StepRecord(step, n_container, sum(q.volume_m3 for q in placed) / volume, p.decision_s))
                message = f"step {step} confirmed ({name or 'item'})"
                step += 1
            elif event == "skip":
                message = f"skipped {rec.get('name') or 'item'}"
            elif event == "undo" and placed:
                last = placed.pop()
                history = [h for h in history if h.step != last.step]
                message = f"undid step {last.step}"
            elif event == "new_container":
                n_container += 1
                placed.clear()
                message = f"container {n_container} started"
            elif event == "error":
                message = f"error: {rec.get('message', '')}"
            elif event == "reconfigure":  # a calibration applied mid-session: the views after it use it
                try:
                    config = reconfigured(rec)
                except ValueError as exc:
                    session.warnings.append(f"{exc}; the configuration before it is kept")
                else:
                    heightmaps.clear()
                    volume = math.prod(config.container.inner_size_m)
                message = "configuration updated (a calibration was applied)"
            elif event == "end_of_recording":
                message = f"end of the {rec.get('camera', '')} recording"
        if message and session.states:  # what the operator did after the last decision (a confirm, an undo)
            snapshot(records[-1]["seq"], AWAIT_ITEM, None, f"{message}; no later decision")
    finally:
        for frames in (picker, container):
            frames.close()
            session.warnings += frames.warnings
    if not session.states:
        raise ValueError(f"{path}: the session holds no decision to review")
    return session
