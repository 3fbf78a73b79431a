"""The staging shelf in a real browser: the instruction names the slot, "Confirm on shelf" puts the
item there (journalled, shown in the Order and shelf panel and in the 3D scene behind the crate),
"Order complete" proposes taking it."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from smartpack.domain import Item
from smartpack.orders import Order, ShelfConfig
from smartpack.recording import SessionRecorder
from smartpack.session import NO_PLACEMENT, PLANNED, SHELVE, Station
from smartpack.sources.sim import SimSource, catalog_items
from smartpack.station import StationConfig
from tests.helpers import free_port, open_page, wait_for

SEED = 1  # with this seed the 18th item fits nowhere in the first crate: it goes on the shelf


@pytest.fixture()
def shelf_dashboard(tmp_path):
    from app.dashboard import Dashboard

    config = StationConfig()
    config = dataclasses.replace(config, shelf=ShelfConfig(slots=2),
                                 planning=dataclasses.replace(config.planning, rollouts=0))
    recorder = SessionRecorder(tmp_path / "recordings", "shelf-browser", config)
    dash = Dashboard(Station(config, SimSource(config, rng=SEED), recorder), port=free_port())
    dash.start()
    yield dash
    dash.stop()
    recorder.close()


def events(dash) -> list[str]:
    path = dash.station.recorder.path / "journal.jsonl"
    return [json.loads(line)["event"] for line in path.read_text().splitlines() if line.strip()]


def magenta_pixels(page) -> int:
    """Pixels of the 3D canvas left of the panel in the magenta of the slot the instruction names
    (``SHELF_TARGET_RGB``, the proposal's too), shaded and anti-aliased ones included."""
    panel_x = int(page.locator("text=Operator").first.bounding_box()["x"]) - 20
    img = cv2.imdecode(np.frombuffer(page.screenshot(), np.uint8), cv2.IMREAD_COLOR)[:, :panel_x, ::-1].astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return int(((r > 120) & (b > 120) & (g < 0.6 * np.minimum(r, b))).sum())


def test_a_shelf_move_and_its_confirmation(browser, shelf_dashboard, artifacts):
    dash = shelf_dashboard
    for _ in range(30):  # the operator places what the station proposes until it proposes the shelf
        shown = wait_for(lambda: dash._shown is not None and dash._shown.phase in (PLANNED, SHELVE) and dash._shown,
                         what="a proposal")
        if shown.phase == SHELVE:
            break
        dash._press("capturing", dash.station.confirm, shown.step).result()
    assert dash._shown.phase == SHELVE, dash._shown.message
    name, slot = dash._shown.item_name, dash._shown.order.decision_slot
    page = open_page(browser, dash)
    page.get_by_text(f"put the {name} on shelf slot {slot + 1}").first.wait_for()
    page.get_by_text("put the held item here").first.wait_for()  # the shelf panel marks the slot
    # The 3D scene: no proposal in the crate, the slot to put it on in magenta behind it, the held item on it.
    assert dash.nodes[f"/shelf/item_{slot + 1}"] and "proposal" not in dash.nodes
    wait_for(lambda: magenta_pixels(page) > 500, timeout_s=60, what="the slot in magenta in the 3D scene")
    assert page.get_by_role("button", name="Confirm placed").is_disabled()
    page.screenshot(path=str(artifacts / "shelf-proposed.png"))
    page.get_by_role("button", name="Confirm on shelf").click()
    page.get_by_text(f"{name} on shelf slot {slot + 1}").first.wait_for()
    wait_for(lambda: "shelved" in events(dash), what="the shelving journalled")
    wait_for(lambda: dash._shown.order.progress.shelf[slot] is not None, what="the item on its slot")
    assert dash._shown.order.progress.shelf[slot].name == name
    page.screenshot(path=str(artifacts / "shelf-on-slot.png"))
    assert dash.view._shelf[f"/shelf/item_{slot + 1}"].size_m[0] == pytest.approx(dash._shown.order.progress
                                                                                  .shelf[slot].w_m)
    # No more goods: the shelf is emptied first, the station proposing the take (in a new crate when the
    # item, which fitted nowhere in this one, still does not).
    page.get_by_role("button", name="Order complete").click()
    wait_for(lambda: "order_ending" in events(dash), what="Order complete journalled")
    wait_for(lambda: dash._shown.order.taking is not None or dash._shown.phase == NO_PLACEMENT, timeout_s=180,
             what="the take, or a new crate for it")
    if dash._shown.order.taking is None:
        page.get_by_text("press New container").first.wait_for()
        page.get_by_role("button", name="New container").click()
        wait_for(lambda: dash._shown.order.taking is not None, timeout_s=180, what="the take in the new crate")
    page.get_by_text(f"take the {name} from shelf slot {slot + 1}").first.wait_for()
    page.get_by_role("button", name="Confirm placed").click()
    wait_for(lambda: "order_complete" in events(dash), timeout_s=180, what="the order closed after the take")
    page.get_by_text("Order 2").first.wait_for()
    page.close()


def test_order_complete_pressed_early_on_a_given_order_says_how_many_goods_were_short(browser, tmp_path, artifacts):
    from app.dashboard import Dashboard

    config = StationConfig()
    config = dataclasses.replace(config, shelf=ShelfConfig(slots=2),
                                 planning=dataclasses.replace(config.planning, rollouts=0))
    goods = [Item(c.w_m, c.h_m, c.d_m, name=c.name) for c in catalog_items(config)]
    first, second = Order("A", tuple(goods[:5])), Order("B", tuple(goods[5:8]))
    recorder = SessionRecorder(tmp_path / "recordings", "short-browser", config)
    dash = Dashboard(Station(config, SimSource(config, rng=SEED), recorder, orders=(first, second)),
                     port=free_port(), live_view_hz=0)
    dash.start()
    try:
        wait_for(lambda: dash._shown is not None and dash._shown.phase == PLANNED, what="a planned step")
        page = open_page(browser, dash)
        page.get_by_text(f"place {goods[0].name} as shown").first.wait_for()
        page.get_by_role("button", name="Confirm placed").click()
        page.get_by_text(f"place {goods[1].name} as shown").first.wait_for()
        page.get_by_role("button", name="Order complete").click()  # goods 2-5 of order A never come
        page.get_by_text("4 goods short, not packed").first.wait_for()
        page.get_by_text(f"place {second.items[0].name} as shown").first.wait_for()  # order B's own first good
        page.get_by_text("Order 2").first.wait_for()
        ending = [r for r in map(json.loads, (recorder.path / "journal.jsonl").read_text().splitlines())
                  if r["event"] == "order_ending"]
        assert [g[3] for g in ending[0]["short"]] == [g.name for g in goods[1:5]]
        page.screenshot(path=str(artifacts / "order-short.png"))
        page.close()
    finally:
        dash.stop()
        recorder.close()
