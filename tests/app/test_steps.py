"""One step numbering everywhere (docs/architecture.md, "Steps"): the status line, the History
chart, review, the export CSV and ``record --steps`` number a session's steps alike, through skips,
undos and new containers."""

from __future__ import annotations

import csv
import io
import re

import pytest

from app.dashboard import start_guarded_server
from app.review import Review
from app.view import StationView
from smartpack.journal.fold import fold
from smartpack.recording import SessionRecorder, read_journal
from smartpack.review_states import load_session
from smartpack.session import PLANNED, Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig
from smartpack.summary import session_summary, summary_csv
from tests.helpers import smartpack


def status_step(view: StationView) -> int:
    return int(re.match(r"\*\*Step (\d+)\*\*", view.status_md.content).group(1))


@pytest.fixture(scope="module")
def operated(tmp_path_factory):
    """A session with a skip, an undo and a new container, drawn in the dashboard's view after every
    command: (session path, [(step on the status line, item name, journal seq)], the view)."""
    cfg = StationConfig()
    root = tmp_path_factory.mktemp("recordings")
    server = start_guarded_server("127.0.0.1", 0, "", ())
    view = StationView(server, cfg)
    shown: list[tuple[int, str, int]] = []
    last = [None]
    with SessionRecorder(root, "steps", cfg) as rec:
        station = Station(cfg, SimSource(cfg, rng=8), rec)

        def draw(st) -> None:
            view.draw(st, last[0])
            last[0] = st
            shown.append((status_step(view), st.item_name, station.journal.state.seq))

        station.subscribe(draw)
        st = station.start()  # step 1
        for command in ("confirm", "skip", "confirm", "undo", "new_container", "confirm"):
            if command == "confirm":
                assert st.phase == PLANNED, st.message
                st = station.confirm(st.step)
            else:
                st = getattr(station, command)()
    yield root / "steps", shown, view
    server.stop()


def test_the_status_line_counts_items_presented(operated):
    _, shown, _ = operated
    # start, confirm 1, skip 2, confirm 3, undo (4 held), new container (4 held), confirm 4.
    assert [s for s, _, _ in shown] == [1, 2, 3, 4, 4, 4, 5]
    names = {}
    for step, name, _ in shown:
        assert names.setdefault(step, name) == name, (step, name, names)  # one item per step


def test_history_review_and_export_number_the_steps_as_the_status_line(operated):
    path, shown, view = operated
    records, _ = read_journal(path / "journal.jsonl")
    state = fold(records)
    # History: one point per placed step not undone (step 3 was undone), at the status line's number.
    assert [h.step for h in state.history] == [1, 4]
    assert list(view.plot.data[0]) == [1.0, 4.0]
    assert [p.step for p in state.placed] == [4] and [b.step for c in state.closed for b in c.placed] == [1]
    # Review: at every seq the live status line was drawn, review shows the same step, in its title too.
    session = load_session(path)
    live = {seq: step for step, _, seq in shown}
    compared = [(live[seq], s.step) for seq, s in zip(session.seqs, session.states) if seq in live]
    assert len(compared) >= 4 and all(a == b for a, b in compared), compared
    review = Review(session, port=0)
    try:
        for k, s in enumerate(session.states):
            review.show(k)
            assert f"· step {s.step} ·" in review.view.status_md.content
    finally:
        review.stop()
    # Export: every row of a step is an attempt at that step's one item; the outcomes say what became of it.
    rows = list(csv.DictReader(io.StringIO(summary_csv(session_summary(path)))))
    by_step: dict[int, list[dict]] = {}
    for row in rows:
        by_step.setdefault(int(row["step"]), []).append(row)
    assert sorted(by_step) == [1, 2, 3, 4, 5]
    assert all(len({r["name"] for r in rs}) == 1 for rs in by_step.values())
    outcome = {step: [r["outcome"] for r in rs] for step, rs in by_step.items()}
    assert outcome[1] == ["placed"] and outcome[2] == ["skipped"] and outcome[3] == ["undone"]
    assert outcome[4][-1] == "placed" and len(outcome[4]) == 3  # before the undo, after it, in container 2
    assert [int(r["container"]) for r in by_step[4]] == [1, 1, 2]
    # Four rows for two items was the old count: now two steps, one name each.


def test_record_steps_records_that_many_steps(tmp_path):
    out = smartpack("record", "--steps", "3", "--seed", "1", "--recordings", str(tmp_path), "--session", "r",
                    timeout_s=300)
    assert out.returncode == 0, out.stderr
    printed = [int(m) for m in re.findall(r"^step (\d+):", out.stdout, re.M)]
    assert printed[0] == 1 and printed[-1] == 3 and sorted(set(printed)) == [1, 2, 3]
    state = fold(read_journal(tmp_path / "r" / "journal.jsonl")[0])
    done = {a.step for a in state.attempts if a.outcome in ("placed", "skipped")}
    assert done == {1, 2, 3} and state.step == 4  # the item of step 4 is presented, and not acted on
    assert "recorded 3 steps" in out.stdout
