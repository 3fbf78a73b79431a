"""The dashboard in a real browser: scene content, the operator's confirmation, two clients, origins."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import websockets.sync.client
from websockets.exceptions import InvalidStatus

from app.dashboard import PROPOSAL_RGB
from smartpack.session import PLANNED


def wait_for(predicate, timeout_s: float = 60.0, what: str = "condition"):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def journal(dash) -> list[dict]:
    path = dash.station.recorder.path / "journal.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def open_page(browser, dash, width: int = 1400, height: int = 900):
    page = browser.new_page(viewport={"width": width, "height": height})
    page.set_default_timeout(120_000)  # software WebGL on a busy 2-core machine is slow
    page.goto(dash.url)
    # The 3D view's canvas (the page also holds hidden plot canvases).
    page.wait_for_function("[...document.querySelectorAll('canvas')].some(c => c.width > 100 && c.height > 100)")
    return page


def magenta_pixels(png: bytes, panel_x: int = 980) -> int:
    """Pixels of the 3D canvas (left of the panel) with the proposal's magenta hue, pure or blended."""
    import cv2

    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[:, :panel_x, ::-1].astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert PROPOSAL_RGB == (255, 0, 255)
    return int(((r - g > 80) & (b - g > 80)).sum())


def test_page_shows_the_station_and_confirm_advances_the_step(browser, dashboard, artifacts):
    dash = dashboard
    wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
    page = open_page(browser, dash)
    page.get_by_text("Step 0").first.wait_for()
    # The scene holds both clouds, the height map, the fitted rectangle and the proposed box.
    for key in ("picker_cloud", "container_cloud", "heightmap", "rectangle", "proposal", "outline"):
        assert key in dash.nodes, key
    assert len(dash.nodes["picker_cloud"].points) > 1000
    assert len(dash.nodes["container_cloud"].points) > 10_000
    time.sleep(3)  # let the software renderer draw the streamed scene
    shot = page.screenshot(path=str(artifacts / "dashboard.png"))
    assert magenta_pixels(shot) > 200  # the proposed placement box is drawn on the canvas
    page.get_by_role("button", name="Confirm placed").click()
    page.get_by_text("Step 1", exact=False).first.wait_for()
    confirms = [e for e in journal(dash) if e["event"] == "confirm"]
    assert [e["step"] for e in confirms] == [0]
    page.screenshot(path=str(artifacts / "dashboard-after-confirm.png"))
    page.close()


def test_two_clients_confirming_at_once_confirm_one_step(browser, dashboard):
    dash = dashboard
    wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
    pages = [open_page(browser, dash, 900, 700) for _ in range(2)]
    for page in pages:
        page.get_by_text("Step 0").first.wait_for()
    # Both pages click at the same instant of the browser's clock, before either hears back.
    at_ms = pages[0].evaluate("Date.now()") + 1500
    for page in pages:
        page.evaluate(
            """at => setTimeout(() => [...document.querySelectorAll('button')]
                   .find(b => b.textContent.includes('Confirm placed')).click(), at - Date.now())""",
            at_ms,
        )
    for page in pages:
        page.get_by_text("Step 1").first.wait_for()
    time.sleep(2)  # any second confirmation would have been processed by now
    assert dash.station.state().step == 1
    events = journal(dash)
    assert [e["step"] for e in events if e["event"] == "confirm"] == [0]
    assert [e["step"] for e in events if e["event"] == "confirm_refused"] == [0]  # the second press arrived
    for page in pages:
        page.close()


def test_foreign_origin_websocket_is_refused(dashboard):
    url = f"ws://127.0.0.1:{dashboard.port}/"
    with pytest.raises(InvalidStatus) as info:
        websockets.sync.client.connect(url, origin="http://evil.example", subprotocols=["viser-v1"], open_timeout=10)
    assert info.value.response.status_code == 403
    # A page served by the dashboard itself may connect.
    with websockets.sync.client.connect(url, origin=f"http://127.0.0.1:{dashboard.port}",
                                        subprotocols=["viser-v1"], open_timeout=10) as ws:
        assert ws.response.status_code == 101  # the handshake went through
