"""The live view in a real browser: the clouds stream while the station waits, the top view and
the buttons lie above the fold at the sizes operators' screens have, a press is still acted on."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from smartpack.session import PLANNED
from tests.helpers import free_port, make_station, open_page, wait_for

# Headless Chromium draws in software on a shared 2-core machine: at the default rate its page
# never idles enough to take a screenshot. The rate is benchmarked (bench_dashboard.py --stream).
TEST_HZ = 2.0

SIZES = ((1600, 1000), (1280, 800))
BUTTONS = ("Confirm placed", "Skip item", "New container", "Undo", "Order complete", "Retry")


def canvas_pixels(page, panel_x: int) -> np.ndarray:
    """The 3D canvas left of the panel, as an (H, W, 3) int array."""
    png = page.screenshot()
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[:, :panel_x].astype(int)


def inside(box: dict | None, width: int, height: int) -> bool:
    return box is not None and box["x"] >= 0 and box["y"] >= 0 and box["x"] + box["width"] <= width \
        and box["y"] + box["height"] <= height


@pytest.fixture()
def live_dashboard(tmp_path):
    from app.dashboard import Dashboard

    station, recorder = make_station(tmp_path)
    dash = Dashboard(station, port=free_port(), live_view_hz=TEST_HZ)
    dash.start()
    yield dash
    dash.stop()
    recorder.close()


def test_the_clouds_stream_and_the_top_view_and_buttons_are_above_the_fold(browser, live_dashboard, artifacts):
    dash = live_dashboard
    wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
    page = open_page(browser, dash, *SIZES[0])
    page.get_by_text("Step 1").first.wait_for()
    # Idle (a proposal shown, nobody pressing): the clouds still change, on the wire and on screen.
    wait_for(lambda: all(len(u) >= 3 for u in dash.stream_updates.values()), what="live-view updates")
    first = np.array(dash.nodes["container_cloud"].points)
    wait_for(lambda: not np.array_equal(np.asarray(dash.nodes["container_cloud"].points), first),
             timeout_s=30, what="a second container cloud")
    panel_x = int(page.locator("text=Operator").first.bounding_box()["x"]) - 20
    before = canvas_pixels(page, panel_x)
    wait_for(lambda: (np.abs(canvas_pixels(page, panel_x) - before).max(axis=2) > 40).sum() > 200,
             timeout_s=90, what="the canvas to show new points")
    for width, height in SIZES:
        page.set_viewport_size({"width": width, "height": height})
        page.wait_for_timeout(1500)  # the panel lays out again
        top_view = page.locator("xpath=//*[text()='height map (top view)']/following::img[1]")
        box = top_view.bounding_box()
        assert inside(box, width, height) and box["height"] > 150, (width, height, box)
        for name in BUTTONS:
            assert inside(page.get_by_role("button", name=name).bounding_box(), width, height), (width, height, name)
        page.screenshot(path=str(artifacts / f"live-view-{width}x{height}.png"))
    # The stream does not hold a press up: Confirm is acted on, and the next step's proposal comes
    # ("planning…" in between is tested on the view: a software-WebGL page may draw both at once).
    page.get_by_role("button", name="Confirm placed").click()
    page.get_by_text("Step 2").first.wait_for()
    assert "planning…" not in dash.view.status_md.content
    page.close()
