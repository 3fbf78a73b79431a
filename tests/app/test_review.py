"""Review mode in a real browser: stepping through a recorded session, read-only."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.review import Review
from smartpack.recording import SessionRecorder
from smartpack.review_states import load_session
from smartpack.session import Station
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig
from tests.helpers import free_port, open_page

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("recordings")
    cfg = StationConfig()
    with SessionRecorder(root, "review-test", cfg) as rec:
        station = Station(cfg, SimSource(cfg, rng=9), rec)
        st = station.start()
        for _ in range(2):
            st = station.confirm(st.step)
        station.skip()
    return root / "review-test"


def test_session_reads_back_as_recorded(recorded):
    session = load_session(recorded)
    assert [s.step for s in session.states] == [1, 2, 3, 4]  # the skipped item was step 3
    assert [len(s.placed) for s in session.states] == [0, 1, 2, 2]
    assert "skipped" in session.states[-1].message
    assert all(s.picker_frame is not None and s.container_frame is not None for s in session.states)
    assert session.states[1].placed[0].x_m == pytest.approx(session.states[0].placement.x_m)
    # The simulated station tells the planner its catalog, and the journal records it.
    assert session.planner == "smart" and session.goods and len(session.goods) == len(SimSource(StationConfig()).goods)


def test_sessions_before_goods_were_recorded_say_so(recorded, tmp_path):
    import json
    import shutil

    old = tmp_path / "old-session"
    shutil.copytree(recorded, old)
    journal = old / "journal.jsonl"
    records = [json.loads(line) for line in journal.read_text().splitlines()]
    for r in records:
        r.pop("goods", None)
    journal.write_text("".join(json.dumps(r) + "\n" for r in records))
    session = load_session(old)
    assert session.goods is None and session.planner == "smart"
    review = Review(session, port=free_port())
    try:
        assert "not recorded" in review.view.planner_md.content
    finally:
        review.stop()


def review_page(browser, session):
    review = Review(session, port=free_port())
    page = open_page(browser, review)
    return review, page


def test_review_steps_through_a_session(browser, recorded, artifacts):
    review, page = review_page(browser, load_session(recorded))
    try:
        n = len(review.session.states)
        page.get_by_text(f"decision 1 of {n}").first.wait_for()
        page.get_by_role("button", name="Next").click()
        page.get_by_text(f"decision 2 of {n}").first.wait_for()
        page.get_by_text("step 1 confirmed").first.wait_for()
        page.get_by_text("· looks ahead with", exact=False).first.wait_for()
        assert "proposal" in review.view.nodes and "container_cloud" in review.view.nodes
        # Read-only: none of the operator's buttons exist in review mode.
        assert page.get_by_role("button", name="Confirm placed").count() == 0
        page.get_by_role("button", name="Play").click()
        page.get_by_text(f"decision {n} of {n}").first.wait_for()
        page.screenshot(path=str(artifacts / "review.png"))
    finally:
        page.close()
        review.stop()


def test_review_the_sample_session(browser):
    session = load_session(SAMPLE)
    assert len(session.states) >= 3 and not session.warnings
    review, page = review_page(browser, session)
    try:
        n = len(session.states)
        page.get_by_text(f"decision 1 of {n}").first.wait_for()
        for k in range(2, 4):
            page.get_by_role("button", name="Next").click()
            page.get_by_text(f"decision {k} of {n}").first.wait_for()
    finally:
        page.close()
        review.stop()


def test_review_warns_of_a_recording_that_lacks_the_frames_the_journal_names(tmp_path):
    """A deleted or emptied container.db3 showed blank views with no word of why."""
    import shutil

    for damage, what in (("delete", "missing"), ("empty", "empty file")):
        session = tmp_path / damage
        shutil.copytree(SAMPLE, session)
        if damage == "delete":
            (session / "container.db3").unlink()
        else:
            (session / "container.db3").write_bytes(b"")
        # Worded as replay and export word it, once for the camera.
        assert load_session(session).warnings == [f"container.db3: {what}; the journal names frame 0"], damage
    assert load_session(SAMPLE).warnings == []


def test_review_warns_of_swapped_recordings(recorded, tmp_path):
    """picker.db3 holding the container camera's frames and vice versa (copied by hand) was reviewed with no word."""
    import shutil

    session = tmp_path / "swapped"
    shutil.copytree(recorded, session)
    picker, container = session / "picker.db3", session / "container.db3"
    picker.rename(session / "tmp.db3")
    container.rename(picker)
    (session / "tmp.db3").rename(container)
    warnings = load_session(session).warnings  # first; then what the swap makes lack (picker.db3 is short)
    assert warnings[0].startswith(
        "picker.db3 and container.db3 are swapped: picker.db3 holds the container camera's frames (serial SIMCONTAINER"
    ), warnings
    assert load_session(recorded).warnings == []


def test_review_shows_the_last_action_and_how_the_session_ended(recorded, tmp_path):
    """Review showed each operator action with the next decision, so the confirm after the last plan of
    a killed session never showed, and it said nothing of how a session ended (killed, on an error)."""
    import json
    import shutil

    killed = tmp_path / "killed"
    shutil.copytree(recorded, killed)
    lines = (killed / "journal.jsonl").read_text().splitlines(keepends=True)
    events = [json.loads(line).get("event") for line in lines]
    second_confirm = [i for i, e in enumerate(events) if e == "confirm"][1]
    (killed / "journal.jsonl").write_text("".join(lines[: second_confirm + 1]))  # killed right after it
    session = load_session(killed)
    assert session.ended == "no session_end (still running, or killed)"
    last = session.states[-1]
    assert last.message.startswith("step 2 confirmed") and len(last.placed) == 2 and last.placement is None
    assert [s.step for s in session.states] == [1, 2, 2]

    failed = tmp_path / "failed"
    shutil.copytree(recorded, failed)
    end = json.loads(lines[-1])
    assert end["event"] == "session_end"
    end["error"] = "container camera: no frame for 5 s (unplugged?)"
    (failed / "journal.jsonl").write_text("".join(lines[:-1]) + json.dumps(end) + "\n")
    review = Review(load_session(failed), port=free_port())
    try:
        assert review.summary_md.content.endswith(
            "the session ended on an error: container camera: no frame for 5 s (unplugged?)")
    finally:
        review.stop()
    assert load_session(recorded).ended == "ended cleanly"


def test_review_of_a_folder_that_is_no_session_says_it_has_no_journal(tmp_path):
    """It blamed a missing station.toml, as if the session had lost its configuration."""
    (tmp_path / "notasession").mkdir()
    (tmp_path / "notasession" / "readme.txt").write_text("not a session")
    with pytest.raises(ValueError, match="notasession/journal.jsonl: no such journal"):
        load_session("notasession", tmp_path)
