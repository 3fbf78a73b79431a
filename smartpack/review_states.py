"""A recorded session as a sequence of ``StationState`` snapshots, one per decision, as recorded.

Pure library code (no UI): ``app.review`` draws these snapshots with the same view as the live
dashboard. Every value shown comes from the journal (measurements, plans, confirmations, timings)
or from the recorded frames (clouds; the height map is rebuilt from the recorded container frame
with the recorded configuration). A damaged session is read as far as it is intact.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from smartpack.domain import Item
from smartpack.heightmap import build_heightmap
from smartpack.journal.fold import SessionState, walk
from smartpack.journal.order_folds import shelf_decided
from smartpack.recording import read_journal, resolve_session, session_end_text
from smartpack.replay import roles_warning
from smartpack.session import StationState
from smartpack.session_frames import SessionFrames
from smartpack.station import StationConfig, load_config


@dataclass
class RecordedSession:
    """A session read back for review."""

    path: Path
    config: StationConfig
    states: list[StationState] = field(default_factory=list)
    """One snapshot per decision (each plan, each measurement that failed, each placement check that did not
    find the item as proposed)."""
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

    Each snapshot is the journal's fold (``smartpack.journal.fold``) at a decision, with the frames
    it names: what the live station showed then, its message included.

    Raises ValueError for a session that cannot be read at all (no directory, no journal, no
    configuration); damage after the start is a warning, and a damaged event is left out.
    """
    path = resolve_session(spec, root)
    records, warnings = read_journal(path / "journal.jsonl")  # first: a folder that is no session has none
    config = load_config(path / "station.toml")
    session = RecordedSession(path, config, warnings=list(warnings))
    picker = SessionFrames(path / "picker.db3", keep=True)
    container = SessionFrames(path / "container.db3", keep=True)
    swapped = roles_warning(config, picker.first(), container.first())
    if swapped:  # shown as recorded, but the views are of the other camera
        session.warnings.append(swapped)
    heightmaps: dict[int, object] = {}
    heightmaps_config = config

    def snapshot(seq: int, s: SessionState, message: str) -> None:
        nonlocal heightmaps, heightmaps_config
        if s.config is not heightmaps_config:  # a calibration applied mid-session: the views after it use it
            heightmaps, heightmaps_config = {}, s.config
        index = s.container_frame
        if index is not None and index not in heightmaps:
            frame = container.find(index)
            heightmaps[index] = build_heightmap(frame, s.config) if frame is not None else None
        session.states.append(StationState(
            version=len(session.states), step=s.step, container=s.container, phase=s.phase, message=message,
            item_name=s.item_name, picker_frame=picker.find(s.picker_frame), container_frame=container.find(index),
            measurement=s.measurement, heightmap=heightmaps.get(index), placement=s.placement, placed=s.placed,
            history=s.history, occupancy=s.occupancy, session_path=str(path), observed=s.observed,
            order=s.order,
        ))
        session.seqs.append(seq)

    state, notes = None, 0
    try:
        for rec, state in walk(records, config):
            kept_out = state.notes[notes:]
            notes = len(state.notes)
            session.warnings += [f"{n}; ignored" if n.damage else str(n) for n in kept_out]
            if kept_out:
                continue
            misplaced = state.checked is not None and not state.checked.check  # the observed pose beside the plan
            if state.planned is not None or (state.measured is not None and not state.measurement) or misplaced:
                snapshot(rec["seq"], state, state.message)
            elif shelf_decided(state) is not None:  # the shelf's word on the plan just shown replaces it
                if session.seqs and session.seqs[-1] == rec["seq"] - 1:
                    del session.states[-1], session.seqs[-1]
                snapshot(rec["seq"], state, state.message)
        if state is not None and session.states:  # what the operator did after the last decision (a confirm)
            last = session.states[-1]
            if (state.message, state.step, state.container, state.placed) != (
                    last.message, last.step, last.container, last.placed):
                snapshot(records[-1]["seq"], state, f"{state.message}; no later decision")
    finally:
        for frames in (picker, container):
            frames.close()
            session.warnings += frames.warnings
    if state is not None:
        session.planner, session.goods = state.planner, state.goods
        session.ended = session_end_text(state.ended_cleanly, state.end_error)
    if not session.states:
        raise ValueError(f"{path}: the session holds no decision to review")
    return session
