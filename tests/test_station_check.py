"""The placement check in the station's cycle: a misplaced item holds the next one back until the
operator accepts it as placed or fixes it and re-checks; the journal, review, replay and export say so."""

from __future__ import annotations

import csv
import io
import math

import pytest

from smartpack.journal import schema as ev
from smartpack.journal.fold import fold
from smartpack.recording import SessionRecorder, read_journal
from smartpack.replay import replay_session
from smartpack.review_states import load_session
from smartpack.session import MISPLACED, PLANNED, Station
from smartpack.sim.world import SimulatedOperator
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig, load_config
from smartpack.summary import session_summary, summary_csv


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A session whose simulated operator errs grossly on every placement: the first item accepted where
    it was seen, the second fixed and re-checked; with every refused press on the way."""
    cfg = StationConfig()
    root = tmp_path_factory.mktemp("recordings")
    seen = {}
    with SessionRecorder(root, "check", cfg) as rec:
        station = Station(cfg, SimSource(cfg, rng=4, operator=SimulatedOperator(gross_error_share=1.0)), rec)
        s = station.start()
        assert s.phase == PLANNED
        s = seen["misplaced"] = station.confirm(s.step)
        # Nothing moves on past the misplaced item: not Skip, New container, Retry, nor a second Confirm.
        for press in (station.skip, station.new_container, station.retry):
            assert press().version == s.version, press.__name__
        assert "not awaiting confirmation" in station.confirm(s.step).message
        assert station.accept_placement(s.step + 1).version == s.version  # a stale step
        seen["accepted"] = station.accept_placement(s.step)
        assert station.accept_placement(s.step).version == seen["accepted"].version  # a double click
        s = seen["second"] = station.confirm(seen["accepted"].step)
        seen["rechecked"] = station.recheck_placement(s.step)
        seen["journal"] = station.journal.state
    return root / "check", seen


def test_a_misplaced_item_waits_for_accept_or_recheck(session):
    _, seen = session
    s = seen["misplaced"]
    assert s.phase == MISPLACED and s.step == 1 and s.observed is not None and not s.observed
    assert s.placement is not None  # the proposal stays, to be drawn beside what was seen
    assert s.message.endswith(f"{s.observed.reason}: fix it and press Re-check, or Accept as placed")
    assert s.observed.reason.startswith(("placed ", "not found")) or "turned" in s.observed.reason
    a = seen["accepted"]
    assert a.phase == PLANNED and a.step == 2 and a.observed is None
    assert a.message.startswith("step 1 accepted as placed")
    placed = a.placed[0]
    if s.observed.found:  # the journal's placement is the pose seen, not the proposal
        assert (placed.x_m, placed.y_m, placed.yaw_rad) == (s.observed.x_m, s.observed.y_m, s.observed.yaw_rad)
        assert placed.z_bottom_m == pytest.approx(max(s.observed.top_m - placed.d_m, 0.0))
    assert seen["second"].phase == MISPLACED and seen["second"].step == 2
    r = seen["rechecked"]
    assert r.phase == PLANNED and r.step == 3, r.message
    assert r.message.startswith("step 2 re-checked") and ", placed as proposed. " in r.message
    assert math.isclose(r.placed[1].x_m, seen["second"].placement.x_m)  # as proposed: the proposal stands


def test_the_journal_folds_to_what_the_station_held_and_says_every_press(session):
    path, seen = session
    records, warnings = read_journal(path / "journal.jsonl")
    assert not warnings
    events = [r["event"] for r in records]
    assert events.count(ev.PLACEMENT_CHECKED) == 3 and events.count(ev.PLACEMENT_ACCEPTED) == 1
    assert events.count(ev.PLACEMENT_RECHECK) == 1
    assert events.count("accept_refused") == 2 and events.count(ev.CONFIRM_REFUSED) == 1
    # The station's state is the fold of what it wrote (all but session_end).
    state = fold(records[:-1], load_config(path / "station.toml"))
    live = seen["journal"]
    assert (state.step, state.phase, state.message, state.placed, state.history) == (
        live.step, live.phase, live.message, live.placed, live.history)
    assert [(a.outcome, a.accepted, a.check_seq) for a in state.attempts] == [
        (a.outcome, a.accepted, a.check_seq) for a in live.attempts]
    assert [(a.step, a.outcome, a.accepted, bool(a.check)) for a in state.attempts if a.outcome == "placed"] == [
        (1, "placed", True, False), (2, "placed", False, True)]


def test_review_replay_and_export_show_the_pose_seen_beside_the_proposal(session):
    path, seen = session
    review = load_session(path)
    misplaced = [s for s in review.states if s.phase == MISPLACED]
    assert len(misplaced) == 2 and all(s.observed is not None and s.placement for s in misplaced)
    assert misplaced[0].message == seen["misplaced"].message
    report = replay_session(path)
    assert report.intact and not report.differences, report.to_dict()
    assert [(c["step"], c["ok"]) for c in report.checks] == [(1, False), (2, False), (2, True)]
    first = report.checks[0]
    assert first["planned"]["x_m"] == pytest.approx(seen["misplaced"].placement.x_m)
    assert first["reason"] == seen["misplaced"].observed.reason
    rows = [r for r in csv.DictReader(io.StringIO(summary_csv(session_summary(path)))) if r["outcome"] == "placed"]
    assert [(r["step"], r["accepted"], r["check"] == "placed as proposed") for r in rows] == [
        ("1", "True", False), ("2", "False", True)]
    obs = seen["misplaced"].observed
    if obs.found:
        assert float(rows[0]["seen_x_mm"]) == pytest.approx(round(obs.x_m * 1e3, 2))
        assert float(rows[0]["offset_mm"]) == pytest.approx(round(obs.offset_m * 1e3, 2))
