r"""The journal's one fold: hand-made event lists, and recorded sessions against the live Station.

The fold (``smartpack.journal.fold``) is the only place that turns journal events into a session's
state: ``test_only_writers_name_events`` reads every module of smartpack/ and app/ and finds event
names (literals or ``smartpack.journal.schema`` constants) only in the journal package and in the
modules that write events (the Station's, the recorder's). By hand: ``git grep -nE
'"(confirm|undo|skip|plan|measurement|reconfigure)"|ev\.[A-Z]' -- smartpack app ':!smartpack/journal'``.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from smartpack.journal import schema as ev
from smartpack.journal.fold import (
    AWAIT_ITEM,
    CAMERA_LOST,
    NO_PLACEMENT,
    PLANNED,
    PLAYBACK_ENDED,
    SessionState,
    fold,
    fold_event,
    folds,
    walk,
)
from smartpack.recording import SessionRecorder, read_journal
from smartpack.review_states import load_session
from smartpack.session import Station, StationState
from smartpack.sources.base import SourceError
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig, load_config
from tests.helpers import Journal

REPO = Path(__file__).resolve().parents[2]
RECORDINGS = sorted(p for p in (REPO / "recordings").iterdir() if (p / "journal.jsonl").exists())


# --- hand-made journals ------------------------------------------------------------------------


def test_a_confirmed_item_is_placed_at_its_plan():
    j = Journal().capture(0).item(0, "tea").add(ev.CONFIRM, step=0, container=1, name="tea")
    s = j.state()
    assert s.step == 1 and [p.name for p in s.placed] == ["tea"] and s.placed[0].x_m == 0.1
    assert s.placement is None and s.phase == AWAIT_ITEM and s.message == "step 1 confirmed (tea)"
    volume = 0.2 * 0.1 * 0.05 / math.prod(StationConfig().container.inner_size_m)
    assert s.occupancy == pytest.approx(volume) and s.history[0].occupancy == pytest.approx(volume)
    s = j.capture(1, occupancy=volume).item(1, "rice").state()
    assert s.phase == PLANNED and s.message == "step 1 confirmed (tea). place rice as shown, then confirm"
    assert [a.outcome for a in s.attempts] == ["placed", "proposed"] and s.attempts[0].occupancy_after == volume


def test_undo_after_skip_takes_out_the_last_placed_item_and_says_its_name():
    j = Journal().capture(0).item(0, "tea").add(ev.CONFIRM, step=0, container=1, name="tea").capture(1)
    j.item(1, "rice").add(ev.SKIP, step=1, name="rice").item(1, "kimbap")
    skipped = j.state()
    assert skipped.message == "skipped rice. place kimbap as shown, then confirm" and skipped.item_name == "kimbap"
    s = j.add(ev.UNDO, step=0, name="tea").capture(1).item(1, "kimbap", presented=False).state()
    assert s.placed == () and s.history == () and s.step == 3  # kimbap keeps its step; tea's is not taken back
    assert s.message == "undid step 1 (tea). place kimbap as shown, then confirm"
    assert [a.outcome for a in s.attempts] == ["undone", "skipped", "proposed", "proposed"]


def test_undo_across_a_new_container_finds_nothing_to_take_out():
    j = Journal().capture(0).item(0, "tea").add(ev.CONFIRM, step=0, container=1, name="tea").capture(1)
    j.item(1, "rice", ok=False).add(ev.NEW_CONTAINER, closed=1, occupancy=0.01, items=1).capture(1, container=2)
    j.item(1, "rice", presented=False)
    s = j.state()
    assert s.step == 2 and [a.step for a in s.attempts] == [1, 2, 2]  # rice keeps its step in the new container
    assert s.container == 2 and s.placed == () and len(s.history) == 1
    assert [(c.container, c.items, [p.name for p in c.placed]) for c in s.closed] == [(1, 1, ["tea"])]
    assert s.message == "container 2 started. place rice as shown, then confirm"
    # The Station journals the press as nothing_to_undo; an undo event here is damage, and changes nothing.
    # The notice comes before the instruction that stands: the proposal is still shown.
    assert (j.add(ev.NOTHING_TO_UNDO, step=1, container=2).state().message
            == "nothing to undo in this container. place rice as shown, then confirm")
    before = j.state()
    after = j.add(ev.UNDO, step=0, name="tea").state()
    assert after.notes[-1].damage and "with nothing placed" in after.notes[-1].text
    assert (after.placed, after.history, after.message) == (before.placed, before.history, before.message)


def test_reconfigure_puts_the_new_configuration_in_force():
    cfg = StationConfig()
    deeper = dataclasses.replace(cfg, container=dataclasses.replace(
        cfg.container, inner_size_m=(*cfg.container.inner_size_m[:2], 2 * cfg.container.inner_size_m[2])))
    j = Journal().capture(0).item(0, "tea").add(ev.CONFIRM, step=0, container=1, name="tea")
    occupancy = j.state(cfg).occupancy
    s = j.add(ev.RECONFIGURE, station_toml=deeper.to_toml()).state(cfg)
    assert s.config == deeper and s.occupancy == pytest.approx(occupancy / 2) and s.message == "configuration updated"
    damaged = j.add(ev.RECONFIGURE, station_toml="not toml [").state(cfg)
    assert damaged.config == deeper and damaged.notes[-1].damage and "reconfigure: not valid TOML" in str(
        damaged.notes[-1])


def test_a_lost_camera_then_retry():
    j = Journal().capture(0).item(0, "tea").add(ev.CONFIRM, step=0, container=1, name="tea")
    s = j.add(ev.ERROR, camera="container", message="no frame for 5 s (unplugged?)").state()
    assert s.phase == CAMERA_LOST and s.placement is None
    assert s.message == "step 1 confirmed (tea). container camera: no frame for 5 s (unplugged?)"
    s = j.add(ev.RETRY, step=1, phase=CAMERA_LOST).capture(1).item(1, "rice").state()
    assert s.phase == PLANNED and s.message == "place rice as shown, then confirm"
    assert [(f.camera, f.message) for f in s.faults] == [("container", "no frame for 5 s (unplugged?)")]


def test_the_end_of_a_playback_ends_the_session():
    j = Journal().capture(0).item(0, "tea").add(ev.CONFIRM, step=0, container=1, name="tea")
    s = j.add(ev.END_OF_RECORDING, camera="container", frames=1, message="end of recording after 1 frames").state()
    assert s.phase == PLAYBACK_ENDED and s.placement is None and not s.ended_cleanly
    assert s.message == ("step 1 confirmed (tea). playback ended: 1 item placed; the container recording has no "
                         "more frames (1 played)")
    s = j.add(ev.SESSION_END, frames={"picker": 1, "container": 1}).state()
    assert s.ended_cleanly and s.end.frames == (("picker", 1), ("container", 1))
    s = Journal().add(ev.SESSION_END, frames={}, error="RuntimeError: driver bug").state()
    assert not s.ended_cleanly and s.end_error == "RuntimeError: driver bug"


def test_a_truncated_journal_folds_as_far_as_it_goes():
    j = Journal().capture(0).item(0, "tea").add(ev.CONFIRM, step=0, container=1, name="tea").capture(1)
    j.item(1, "rice").add(ev.SKIP, step=1, name="rice").add(ev.SESSION_END, frames={})
    states = [state for _, state in walk(j.records, StationConfig())]
    for k in range(len(j.records) + 1):
        s = fold(j.records[:k], StationConfig())
        assert repr(s) == repr(states[k - 1] if k else SessionState(config=StationConfig())), k
        assert s.notes == () and s.ended_cleanly == (k == len(j.records))


def test_an_unknown_event_is_noted_and_changes_nothing_else():
    j = Journal().capture(0).item(0, "tea")
    before = j.state()
    s = j.add("scale_weighed", step=0, mass_kg=0.25).state()
    assert len(s.notes) == 1 and not s.notes[0].damage and "unknown event 'scale_weighed'" in str(s.notes[0])
    assert dataclasses.replace(s, notes=(), events=before.events, seq=before.seq, t_last=before.t_last) == before


def test_a_damaged_event_is_noted_and_the_state_stays():
    j = Journal().capture(0).item(0, "tea")
    rec = dict(j.records[-2], seq=len(j.records), w_m="abc")  # a measurement with a word for a number
    s = fold([*j.records, rec], StationConfig())
    assert s.notes[-1].damage and str(s.notes[-1]) == f"journal seq {rec['seq']}: measurement w_m must be a number " \
                                                      "or null, got 'abc'"
    assert len(s.attempts) == 1 and s.phase == PLANNED
    assert fold(Journal().records[1:]).notes[0].text.startswith("line 1 is not a format 1 journal header")


def test_a_journal_without_item_names_forgets_the_last_name():
    """Live cameras name no item; journals before item_presented was always written have none: the
    next item's measurement is of an unnamed item."""
    j = Journal().capture(0).item(0, "tea").add(ev.CONFIRM, step=0, container=1, name="tea").capture(1)
    measured, planned = ({k: v for k, v in r.items() if k not in ("seq", "t", "event")} for r in j.records[4:6])
    s = j.add(ev.MEASUREMENT, **measured).add(ev.PLAN, **planned).state()
    assert s.item_name == "" and s.message == "step 1 confirmed (tea). place the item as shown, then confirm"
    assert [a.name for a in s.attempts] == ["tea", ""]


def test_an_event_has_one_transition():
    with pytest.raises(ValueError, match="has a transition already"):
        folds(ev.CONFIRM)(lambda state, rec: state)


# --- recorded sessions against the live Station ----------------------------------------------------


class UnpluggableSource(SimSource):
    """The simulated station whose cameras can be unplugged."""

    unplugged: tuple[str, ...] = ()

    def container_frame(self):
        if "container" in self.unplugged:
            raise SourceError("no frame for 5 s (unplugged?)")
        return super().container_frame()

    def picker_frame(self):
        if "picker" in self.unplugged:
            raise SourceError("no frame for 5 s (unplugged?)")
        return super().picker_frame()


def _same_value(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return a == b


def _same_fields(a, b) -> bool:
    """Two dataclass values (or None) with the same fields, NaN equal to NaN."""
    if a is None or b is None:
        return a is None and b is None
    return all(_same_value(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))


@dataclasses.dataclass
class LiveSession:
    path: Path
    commands: list[tuple[int, StationState]]
    """(the last seq written, the Station's snapshot) after each command."""
    folded: dict[int, str]
    """seq -> repr of the Station's own fold after that event."""


def operate(station: Station, source: UnpluggableSource, cfg: StationConfig) -> None:
    """Every command, and a fault of each camera."""

    def place() -> StationState:
        state = station.state()
        return station.confirm(state.step) if state.phase == PLANNED else station.new_container()

    station.start()
    place()
    station.skip()
    place()
    station.undo()
    station.undo()
    station.undo()  # nothing to undo
    place()
    station.new_container()
    station.undo()  # nothing in the new container
    place()
    station.reconfigure(dataclasses.replace(cfg, planning=dataclasses.replace(cfg.planning, margin_m=0.01)))
    place()
    source.unplugged = ("container",)
    place()
    station.skip()
    station.retry()
    source.unplugged = ()
    station.retry()
    station.skip(seen_version=0)  # a press on a state long gone
    station.confirm(99)
    held = source.held
    source.held = None  # the picker lets go: nothing to measure
    station.retry()
    assert station.poll() is None  # the same failure again: not journalled
    source.unplugged = ("picker",)
    station.poll()
    source.unplugged = ()
    source.held = held
    station.retry()
    place()


@pytest.fixture(scope="module")
def live(tmp_path_factory) -> LiveSession:
    cfg = StationConfig()
    root = tmp_path_factory.mktemp("recordings")
    source = UnpluggableSource(cfg, rng=5)
    recorder = SessionRecorder(root, "live", cfg)
    station = Station(cfg, source, recorder)
    session = LiveSession(recorder.path, [], {})
    station.journal.observers.append(lambda rec, state: session.folded.__setitem__(rec["seq"], repr(state)))
    station.subscribe(lambda state: session.commands.append((station.journal.state.seq, state)))
    operate(station, source, cfg)
    station.close()
    return session


def test_the_scripted_session_did_every_command(live):
    events = {r["event"] for r in read_journal(live.path / "journal.jsonl")[0]}
    assert events >= {ev.CONFIRM, ev.SKIP, ev.UNDO, ev.NOTHING_TO_UNDO, ev.NEW_CONTAINER, ev.RECONFIGURE, ev.RETRY,
                      ev.POLL, ev.ERROR, "skip_refused", ev.CONFIRM_REFUSED}
    assert {s.phase for _, s in live.commands} >= {PLANNED, AWAIT_ITEM, CAMERA_LOST}
    assert any(s.message.startswith("undid step") for _, s in live.commands)


def test_the_journal_on_disk_folds_to_what_the_live_station_held(live):
    records, warnings = read_journal(live.path / "journal.jsonl")
    assert not warnings
    states = {rec["seq"]: state for rec, state in walk(records, load_config(live.path / "station.toml"))}
    # After every event: the Station's own fold is the fold of the journal read back.
    assert live.folded == {seq: repr(states[seq]) for seq in live.folded}
    assert len(live.folded) == len(records) - 2  # all but the recorder's header and session_end
    # After every command: what the operator saw is the fold, and the measurement what the Station measured.
    for seq, shown in live.commands:
        s = states[seq]
        assert (shown.step, shown.container, shown.phase, shown.message, shown.item_name) == (
            s.step, s.container, s.phase, s.message, s.item_name), seq
        assert shown.placed == s.placed and shown.history == s.history and shown.occupancy == s.occupancy, seq
        assert _same_fields(shown.placement, s.placement), seq
        if shown.measurement is not None and s.measurement is not None:
            # A look while waiting that found the same failure is not journalled: its code is the journal's.
            assert shown.measurement.code == s.measurement.code, seq
            assert not shown.measurement or _same_fields(shown.measurement, s.measurement), seq


def test_journals_from_before_retry_and_poll_were_written_read_back_the_same(live):
    """Without its retry, poll and nothing_to_undo events (written since 2026-12-17), the live session's
    journal still folds to what the Station showed after every command that journalled anything else."""
    records, _ = read_journal(live.path / "journal.jsonl")
    kept = [r for r in records if r["event"] not in (ev.RETRY, ev.POLL, ev.NOTHING_TO_UNDO)]
    assert len(kept) < len(records) - 3
    old_seq = {r["seq"]: k for k, r in enumerate(kept)}
    states = [s for _, s in walk([dict(r, seq=k) for k, r in enumerate(kept)], load_config(live.path / "station.toml"))]
    compared = 0
    for seq, shown in live.commands:
        if seq in old_seq:
            s = states[old_seq[seq]]
            assert (shown.step, shown.container, shown.phase, shown.message) == (
                s.step, s.container, s.phase, s.message), seq
            compared += 1
    assert compared >= len(live.commands) - 3


def test_review_shows_what_the_live_station_said(live):
    """Review said "undid step 4" where the live view said "undid step 4 (triangle kimbap)"."""
    review = load_session(live.path)
    assert not review.warnings, review.warnings
    said = {seq: shown.message for seq, shown in live.commands}
    matched = [(seq, state.message) for seq, state in zip(review.seqs, review.states, strict=True) if seq in said]
    assert len(matched) >= len(review.states) // 2
    assert all(message == said[seq] for seq, message in matched), matched
    undone = [m for _, m in matched if m.startswith("undid step")]
    assert undone and all("(" in m.split(".")[0] for m in undone), undone


def check_fold_against_recorded_fields(records: list[dict], config: StationConfig) -> int:
    """The fold before each event agrees with the state the recording Station wrote into it (step,
    container, occupancy, names); returns the number of facts checked."""
    checked = confirms = 0
    # Journals before one step numbering (docs/architecture.md, "Steps") wrote the number of
    # confirmations so far as the step; the first item is step 1 in those since.
    numbered = next((r["step"] == 1 for r in records if r["event"] == ev.ITEM_PRESENTED), True)
    state = fold(records[:0], config)
    for rec in records:
        event = rec["event"]
        if event in (ev.ITEM_PRESENTED, ev.MEASUREMENT, ev.PLAN, ev.SKIP, ev.CONTAINER_CAPTURE, ev.CONFIRM):
            step = fold_event(state, rec).step if numbered else confirms
            assert rec["step"] == step, rec
            checked += 1
        confirms += event == ev.CONFIRM
        if event in (ev.CONFIRM, ev.CONTAINER_CAPTURE):
            assert rec["container"] == state.container, rec
            checked += 1
        if event == ev.CONTAINER_CAPTURE:
            assert rec["occupancy"] == pytest.approx(state.occupancy, abs=1e-12), rec
            checked += 1
        if event in (ev.CONFIRM, ev.SKIP):
            assert (rec["name"] or "") == state.item_name, rec
            checked += 1
        if event == ev.UNDO and numbered:
            assert (rec["step"], rec["name"] or "") == (state.placed[-1].step, state.placed[-1].name), rec
            checked += 1
        if event == ev.NEW_CONTAINER:
            assert (rec["closed"], rec["items"]) == (state.container, len(state.placed)), rec
            assert rec["occupancy"] == pytest.approx(state.occupancy, abs=1e-12), rec
            checked += 2
        state = fold_event(state, rec)
        assert not state.notes, state.notes
    return checked


@pytest.mark.parametrize("session", RECORDINGS, ids=[p.name for p in RECORDINGS])
def test_every_recorded_session_folds_as_its_station_held_it(session):
    records, warnings = read_journal(session / "journal.jsonl")
    assert not warnings
    checked = check_fold_against_recorded_fields(records, load_config(session / "station.toml"))
    # The committed sample must exercise the check; a session recorded here by `make run` may be
    # a few clicks long (the folder's other sessions are ignored by git, but folded all the same).
    assert checked > 10 or session.name != "sample"


def test_the_committed_sample_is_among_the_recorded_sessions():
    assert REPO / "recordings" / "sample" in RECORDINGS


def test_sessions_the_tests_record_fold_as_their_station_held_them(live, tmp_path):
    exe = Path(sys.executable).with_name("smartpack")
    out = subprocess.run([str(exe), "record", "--steps", "3", "--seed", "2", "--recordings", str(tmp_path),
                          "--session", "cli", "--quiet"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    for session in (live.path, tmp_path / "cli"):
        records, _ = read_journal(session / "journal.jsonl")
        assert check_fold_against_recorded_fields(records, load_config(session / "station.toml")) > 10
        assert fold(records).ended_cleanly


def test_a_station_with_no_recorder_folds_its_events_too():
    cfg = StationConfig()
    station = Station(cfg, SimSource(cfg, rng=5))
    seen = []
    station.journal.observers.append(lambda rec, state: seen.append(json.loads(json.dumps(rec))))
    state = station.confirm(station.start().step)
    assert state.step == 2 and len(state.placed) == 1 and state.phase in (PLANNED, NO_PLACEMENT)
    assert repr(fold([station.journal.header, *seen], cfg)) == repr(station.journal.state)


EVENTS = {v for k, v in vars(ev).items() if k.isupper() and isinstance(v, str)} | {*ev.STALE_REFUSED,
                                                                                   *ev.CHECK_REFUSED}
WRITERS = {"smartpack/session.py", "smartpack/cycle.py", "smartpack/recording.py"}
# Replay labels each difference with the name of the event it re-ran (rec["event"]), and reads nothing else of it.
LABELS = {("smartpack/replay.py", "event")}


def journal_uses(path: Path) -> set[str]:
    """The events ``path`` names through the schema (``ev.NAME``), and "event" if it reads a record's event name."""
    uses = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "ev":
            value = getattr(ev, node.attr)
            uses |= {value} if isinstance(value, str) and value in EVENTS else set()
        if isinstance(node, ast.Subscript):
            key = node.slice
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "get":
            key = node.args[0] if node.args else None
        else:
            key = None
        if isinstance(key, ast.Constant) and key.value == "event":
            uses.add("event")
    return uses


def test_only_writers_name_events():
    """No module but the journal package and the writers looks at which event a record is."""
    users = {}
    for path in sorted([*(REPO / "smartpack").rglob("*.py"), *(REPO / "app").rglob("*.py")]):
        rel = path.relative_to(REPO).as_posix()
        if not rel.startswith("smartpack/journal/"):
            users[rel] = {use for use in journal_uses(path) if (rel, use) not in LABELS}
    assert {rel for rel, uses in users.items() if uses} <= WRITERS, {
        rel: uses for rel, uses in users.items() if uses and rel not in WRITERS}
    assert {ev.CONFIRM, ev.UNDO, ev.PLAN, ev.MEASUREMENT} <= users["smartpack/session.py"] | users["smartpack/cycle.py"]

