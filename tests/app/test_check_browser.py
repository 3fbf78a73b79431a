"""The placement check in a real browser: on the simulated station whose operator errs grossly, a
Confirm shows the warning and the observed footprint beside the proposal; Re-check (the item put
right) and Accept as placed (left as seen) each let the next item come."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from app.scene import OBSERVED_RGB
from smartpack.recording import SessionRecorder, read_journal
from smartpack.session import MISPLACED, PLANNED, Station
from smartpack.sim.world import SimulatedOperator
from smartpack.sources.sim import SimSource
from smartpack.station import StationConfig
from tests.helpers import free_port, open_page, wait_for


def yellow_pixels(png: bytes) -> int:
    """Pixels with the observed footprint's yellow (``OBSERVED_RGB``), anti-aliased edges included."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].astype(int)
    target = np.array(OBSERVED_RGB)
    return int((np.abs(img - target).max(axis=2) < 40).sum())


@pytest.fixture()
def erring_dashboard(tmp_path):
    from app.dashboard import Dashboard

    config = StationConfig()
    recorder = SessionRecorder(tmp_path / "recordings", "check-browser", config)
    source = SimSource(config, rng=4, operator=SimulatedOperator(gross_error_share=1.0))
    dash = Dashboard(Station(config, source, recorder), port=free_port(), live_view_hz=0)
    dash.start()
    yield dash
    dash.stop()
    recorder.close()


def test_a_misplaced_item_shows_the_warning_and_footprint_and_accept_and_recheck_work(browser, erring_dashboard,
                                                                                       artifacts):
    dash = erring_dashboard
    wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
    page = open_page(browser, dash, 1600, 1000)
    page.get_by_text("Step 1").first.wait_for()
    top_view = page.locator("xpath=//*[text()='height map (top view)']/following::img[1]")
    assert yellow_pixels(top_view.screenshot()) < 20  # nothing observed yet
    page.get_by_role("button", name="Confirm placed").click()
    page.get_by_text("not placed as proposed").first.wait_for()
    shown = wait_for(lambda: dash._shown.phase == MISPLACED and dash._shown, what="the misplaced state")
    reason = shown.observed.reason
    page.get_by_text(reason, exact=False).first.wait_for()  # "placed 36 mm to the right, turned 88 degrees"
    assert "observed" in dash.nodes or not shown.observed.found  # the yellow outline in the 3D scene
    if shown.observed.found:
        wait_for(lambda: yellow_pixels(top_view.screenshot()) > 100, timeout_s=60, what="the yellow footprint")
        page.get_by_text("⚠ seen", exact=False).first.wait_for()
    # Until the operator says, the next item waits: no Confirm, no Skip.
    assert page.get_by_role("button", name="Confirm placed").is_disabled()
    assert page.get_by_role("button", name="Skip item").is_disabled()
    page.screenshot(path=str(artifacts / "check-misplaced.png"))
    page.get_by_role("button", name="Re-check").click()  # the simulated operator puts it right
    page.get_by_text("step 1 re-checked", exact=False).first.wait_for()
    page.get_by_text("Step 2").first.wait_for()
    assert page.get_by_role("button", name="Re-check").count() == 0
    wait_for(lambda: yellow_pixels(top_view.screenshot()) < 20, timeout_s=60, what="the footprint gone")
    # The next one is misplaced too: left where it is.
    wait_for(lambda: dash._shown.phase == PLANNED and dash._shown.step == 2, what="step 2 planned")
    page.get_by_role("button", name="Confirm placed").click()
    page.get_by_role("button", name="Accept as placed").click()
    page.get_by_text("step 2 accepted as placed", exact=False).first.wait_for()
    page.get_by_text("Step 3").first.wait_for()
    events = [r["event"] for r in read_journal(dash.station.recorder.path / "journal.jsonl")[0]]
    assert events.count("placement_recheck") == 1 and events.count("placement_accepted") == 1
    checks = [a.check for a in dash.station.journal.state.attempts if a.check is not None]
    assert [bool(c) for c in checks] == [True, False]  # step 1 put right, step 2 left as seen
    page.close()
