"""The dashboard in a real browser: scene content, the operator's confirmation, two clients, origins."""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

import numpy as np
import pytest
import websockets.sync.client
from websockets.exceptions import InvalidStatus

from app.dashboard import PROPOSAL_RGB
from smartpack.session import PLANNED, PLAYBACK_ENDED
from tests.helpers import free_port, open_page, wait_for

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample"


def journal(dash) -> list[dict]:
    path = dash.station.recorder.path / "journal.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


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
    page.get_by_text("Step 1").first.wait_for()
    # The simulated station knows its catalog: the planner line says so, and the plan what it was told.
    page.get_by_text(f"assortment of {len(dash.station.goods)} known goods").first.wait_for()
    # The scene holds both clouds, the height map, the fitted rectangle and the proposed box.
    for key in ("picker_cloud", "container_cloud", "heightmap", "rectangle", "proposal", "outline"):
        assert key in dash.nodes, key
    assert len(dash.nodes["picker_cloud"].points) > 300  # clouds come from frames at half the width
    assert len(dash.nodes["container_cloud"].points) > 10_000
    # Look straight down into the container, where the proposal is, whatever the default view.
    L, W, _ = dash.station.config.container.inner_size_m
    for client in dash.server.get_clients().values():
        client.camera.position, client.camera.look_at = (L / 2, W / 2 - 0.01, 1.2), (L / 2, W / 2, 0.0)
    # The software renderer and the camera's move take a while on a busy machine: look until the
    # proposed placement box shows on the canvas.
    wait_for(lambda: magenta_pixels(page.screenshot(path=str(artifacts / "dashboard-top.png"))) > 200,
             timeout_s=90, what="the magenta proposal box on the canvas")
    page.get_by_role("button", name="Confirm placed").click()
    page.get_by_text("Step 2", exact=False).first.wait_for()
    confirms = [e for e in journal(dash) if e["event"] == "confirm"]
    assert [e["step"] for e in confirms] == [1]
    page.screenshot(path=str(artifacts / "dashboard-after-confirm.png"))
    page.close()


def test_two_clients_confirming_at_once_confirm_one_step(browser, dashboard):
    dash = dashboard
    wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
    pages = [open_page(browser, dash, 900, 700) for _ in range(2)]
    for page in pages:
        page.get_by_text("Step 1").first.wait_for()
    # Both operators press while their page shows step 1, before either hears back.
    click = """() => {
        const sawStep1 = document.body.innerText.includes('Step 1');
        [...document.querySelectorAll('button')].find(b => b.textContent.includes('Confirm placed')).click();
        return sawStep1;
    }"""
    saw_step_1 = [page.evaluate(click) for page in pages]
    assert saw_step_1 == [True, True]
    for page in pages:
        page.get_by_text("Step 2").first.wait_for()
    time.sleep(3)  # any second confirmation would have been processed by now
    assert dash.station.state().step == 2
    events = journal(dash)
    assert [e["step"] for e in events if e["event"] == "confirm"] == [1]
    # The second press either reached the server and was refused for step 1, or hit a button that
    # had already been replaced by step 2's (viser drops those): never a confirmation of step 2.
    assert all(e["step"] == 1 for e in events if e["event"] == "confirm_refused")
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


@contextlib.contextmanager
def raw_client(dash):
    """A websocket client of the dashboard that can press any button by its uuid, stale ones too."""
    import viser
    from viser._messages import ViewerCameraMessage

    with websockets.sync.client.connect(
        f"ws://127.0.0.1:{dash.port}/", origin=f"http://127.0.0.1:{dash.port}",
        subprotocols=[f"viser-v{viser.__version__}"], max_size=None, open_timeout=10,
    ) as ws:
        # viser counts a client as connected once it has reported its camera.
        _send(ws, ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 1.0, 0.01, 100.0, 480, 640,
                                      (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)))
        wait_for(lambda: len(dash.server.get_clients()) == 1, what="the raw client to register")
        yield ws


def _send(ws, message) -> None:
    import msgspec

    ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))


def press(ws, uuid: str) -> None:
    from viser._messages import GuiUpdateMessage

    _send(ws, GuiUpdateMessage(uuid, {"value": True}))


def test_a_stale_press_cannot_confirm_the_next_step(dashboard):
    """A client that still shows step 1's button (its updates are late) presses it after another
    client's confirmation moved the station to step 2: step 2 stays unconfirmed. The same message
    for the current button does confirm, so the press itself gets through."""
    dash = dashboard
    wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
    stale_uuid = dash.confirm_btn._impl.uuid
    with raw_client(dash) as ws:
        dash._run(dash.station.confirm, 1).result()  # the other client's confirmation
        wait_for(lambda: dash._shown.step == 2 and dash._shown.phase == PLANNED, what="step 2 planned")
        press(ws, stale_uuid)
        time.sleep(3)
        assert dash.station.state().step == 2
        assert [e["step"] for e in journal(dash) if e["event"] == "confirm"] == [1]
        press(ws, dash.confirm_btn._impl.uuid)
        wait_for(lambda: dash.station.state().step == 3, what="the current button's confirmation")


def test_a_double_press_on_undo_takes_one_item_out(dashboard):
    """A double-click on Undo once emptied the container, two presses on Skip skipped an item nobody
    saw: Skip, New container and Undo act on the state they were pressed on, once."""
    dash = dashboard
    wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
    for step in (1, 2):
        dash._run(dash.station.confirm, step).result()
    wait_for(lambda: dash._shown.step == 3 and len(dash._shown.placed) == 2, what="two items placed")
    with raw_client(dash) as ws:
        undo, skip = dash.undo_btn._impl.uuid, dash.skip_btn._impl.uuid
        press(ws, undo)
        press(ws, undo)  # the double-click's second press
        wait_for(lambda: len(dash.station.state().placed) == 1, what="the first undo")
        press(ws, skip)  # pressed on the state before the undo
        time.sleep(3)  # any second undo or the skip would have been processed by now
        assert len(dash.station.state().placed) == 1
        events = [e["event"] for e in journal(dash)]
        assert events.count("undo") == 1 and events.count("skip") == 0
        press(ws, dash.undo_btn._impl.uuid)  # the current button does act
        wait_for(lambda: len(dash.station.state().placed) == 0, what="the current button's undo")


def test_the_end_of_a_playback_shows_as_the_end_not_as_a_lost_camera(browser, tmp_path):
    """``serve --source playback`` played to the end showed the red "Camera lost" and a Retry that
    could never work; a recording that has no more frames is the end of the session."""
    from app.dashboard import Dashboard
    from smartpack.recording import SessionRecorder
    from smartpack.session import Station
    from smartpack.sources import open_source
    from smartpack.station import load_config

    config = load_config(SAMPLE / "station.toml")
    source = open_source("playback", config, picker_recording=SAMPLE / "picker.db3",
                         container_recording=SAMPLE / "container.db3")
    recorder = SessionRecorder(tmp_path / "recordings", "playback-end", config)
    # The sample was planned with seed 1: with it the proposals are where the recording's items went, so
    # the placement check passes each confirm (another seed may propose another spot, seen as misplaced).
    dash = Dashboard(Station(config, source, recorder, rng=1), port=free_port())
    try:
        dash.start()
        page = open_page(browser, dash, 900, 700)
        page.get_by_text("Step 1").first.wait_for()
        while dash._shown.phase == PLANNED:  # the operator confirms each proposal
            dash._run(dash.station.confirm, dash._shown.step).result()
        state = dash._shown
        assert state.phase == PLAYBACK_ENDED, state.message
        placed = len(state.placed)
        assert placed == 4
        page.get_by_text("Playback ended", exact=True).first.wait_for()  # the notification's title
        page.get_by_text(f"playback ended: {placed} items placed; the container recording has no more frames").first \
            .wait_for()
        assert page.get_by_text("camera lost").count() == 0  # neither the status line nor a notification
        for name in ("Retry", "Skip item", "New container", "Undo", "Confirm placed"):
            button = page.get_by_role("button", name=name)
            wait_for(button.is_disabled, timeout_s=30, what=f"{name} disabled")
        page.close()
    finally:
        dash.stop()
        source.close()


def test_a_new_client_starts_at_the_default_view(browser, dashboard):
    """The view the line-of-sight test checks (``scene.default_camera_pose``) is the one a browser opens with."""
    from app.scene import default_camera_pose

    position, look_at = default_camera_pose(dashboard.station.config)

    def at_default_view() -> bool:
        for client in dashboard.server.get_clients().values():
            try:
                here = (client.camera.position, client.camera.look_at)
            except AssertionError:  # viser: the client has not reported its camera yet
                continue
            if np.allclose(here[0], position, atol=1e-3) and np.allclose(here[1], look_at, atol=1e-3):
                return True
        return False

    page = open_page(browser, dashboard)
    wait_for(at_default_view, timeout_s=60, what="the browser's camera at the default view")
    page.close()
