"""What the operator's panels show, drawn from real station states (viser's GUI state, no browser)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app import scene
from app.dashboard import start_guarded_server
from app.view import StationView
from smartpack.domain import Placement
from smartpack.placement_check import PlacementObservation
from smartpack.session import CAMERA_LOST, MISPLACED, PLANNED, Station
from smartpack.station import StationConfig
from tests.helpers import FlakySource


@pytest.fixture
def station_and_view():
    """A simulated station whose container camera can be unplugged, and a view on a real viser server."""
    cfg = StationConfig()
    server = start_guarded_server("127.0.0.1", 0, "", ())
    try:
        yield Station(cfg, FlakySource(cfg, rng=5)), StationView(server, cfg)
    finally:
        server.stop()


def test_no_proposal_is_shown_while_the_container_camera_is_lost(station_and_view):
    """The last proposal and the height map from before the loss stayed on screen: the operator
    could take them for the current plan."""
    station, view = station_and_view
    planned = station.start()
    assert planned.phase == PLANNED
    view.draw(planned, None)
    assert {"proposal", "heightmap"} <= set(view.nodes) and view.plan_md.content.startswith("x ")
    p = planned.placement
    assert f"told the assortment · {p.rollouts} rollouts" in view.plan_md.content and p.rollouts > 0
    assert view.hm_img.image.any()
    station.source.unplugged = True
    lost = station.confirm(planned.step)
    assert lost.phase == CAMERA_LOST
    view.draw(lost, planned)
    assert "proposal" not in view.nodes and "heightmap" not in view.nodes
    assert view.plan_md.content == "–" and not np.asarray(view.hm_img.image).any()
    assert "camera lost" in view.status_md.content.lower()


def test_a_step_without_frames_shows_no_other_steps_clouds(station_and_view):
    """Review of a truncated picker.db3: the steps past the damage kept the last good step's picker
    image and cloud, so a supervisor saw another object under this step's measurement."""
    station, view = station_and_view
    planned = station.start()
    view.draw(planned, None)
    assert {"picker_cloud", "container_cloud"} <= set(view.nodes) and np.asarray(view.picker_img.image).any()
    lacking = dataclasses.replace(planned, picker_frame=None, container_frame=None)
    view.draw(lacking, planned)
    assert "picker_cloud" not in view.nodes and "container_cloud" not in view.nodes
    assert not np.asarray(view.picker_img.image).any()


def test_a_failed_plan_shows_its_decision_time(station_and_view):
    """The planner ran and found no placement: the panel said only why, not how long it took."""
    station, view = station_and_view
    failed = Placement(reason="no feasible placement: no stable position under H_max", decision_s=0.0123,
                       planner="smart")
    view.draw(dataclasses.replace(station.start(), placement=failed), None)
    assert view.plan_md.content.startswith("no placement: no feasible placement")
    assert "decision 12.3 ms (smart)" in view.plan_md.content


def test_the_live_view_updates_a_cloud_in_place(station_and_view):
    """A stream update sends the new points and colours of the same node (no new node, no re-add)."""
    station, view = station_and_view
    state = station.start()
    view.draw(state, None)
    node = view.nodes["container_cloud"]
    before = np.array(node.points)
    view.stream_cloud("container", station.source.preview_frame("container"))
    assert view.nodes["container_cloud"] is node
    assert len(node.points) > 10_000 and not np.array_equal(np.asarray(node.points), before)
    assert len(node.colors) == len(node.points)


def test_a_press_says_planning_at_once_and_an_observed_footprint_shows_beside_the_proposal(station_and_view):
    from app import scene

    station, view = station_and_view
    state = station.start()
    view.draw(state, None)
    assert "proposal" in view.nodes and "front" in view.nodes["proposal_front_label"].text
    view.show_planning("capturing the container")
    assert "planning…" in view.status_md.content and "planning…" in view.plan_md.content
    assert "proposal" not in view.nodes
    view.draw(state, state)  # the next state arrives: the proposal is back
    plain = np.asarray(view.hm_img.image).copy()
    p = state.placement
    view.show_observed(scene.Footprint(p.x_m + 0.03, p.y_m, p.w_m, p.h_m, p.yaw_rad, p.h_thres_m + p.d_m))
    assert "observed" in view.nodes and not np.array_equal(np.asarray(view.hm_img.image), plain)
    view.show_observed(None)
    assert "observed" not in view.nodes and np.array_equal(np.asarray(view.hm_img.image), plain)
    # A state's own check: drawn while it is misplaced, gone with the next state that has none.
    obs = PlacementObservation(True, False, p.x_m + 0.034, p.y_m, p.yaw_rad, p.h_thres_m + p.d_m, 0.034, 0.0, 0.0,
                               "placed 34 mm to the right")
    view.draw(dataclasses.replace(state, phase=MISPLACED, observed=obs), state)
    assert "observed" in view.nodes and "not placed as proposed" in view.status_md.content
    assert "**⚠ seen** at x" in view.plan_md.content and "34 mm and 0° from the proposal" in view.plan_md.content
    view.draw(state, state)
    assert "observed" not in view.nodes and np.array_equal(np.asarray(view.hm_img.image), plain)


def test_the_planner_line_says_greedy_when_rollouts_are_off_though_goods_are_known():
    """With ``planning.rollouts`` 0 the station plans greedily whatever it was told. The line says what is
    configured; what each decision was told (with orders the order, on a shelf take nothing) is on its plan."""
    from app.view import planner_text

    on = planner_text("smart", 45, rollouts=8)
    assert on == ("planner **smart** · assortment of 45 known goods · looks ahead with 8 rollouts when told what "
                  "may come")
    off = planner_text("smart", 45, rollouts=0)
    assert "looks ahead" not in off and off.endswith("45 known goods · greedy, no lookahead (`planning.rollouts` 0)")
    assert planner_text("smart", 0, rollouts=0).startswith("planner **smart** · no assortment known · greedy")
    assert planner_text("dbl", 45, rollouts=0) == "planner **dbl**"


def test_the_order_panel_counts_the_goods_an_order_ended_without():
    from app.view import order_text
    from smartpack.journal import schema as ev
    from smartpack.session import StationState
    from tests.helpers import Journal

    goods = [[0.2, 0.1, 0.05, "tea"], [0.3, 0.1, 0.05, "rice"], [0.25, 0.1, 0.05, "kimbap"]]
    j = Journal().add(ev.ORDER_STARTED, order="A", goods=goods).capture(0).item(0, "tea")
    j.add(ev.CONFIRM, step=0, container=1, name="tea").capture(1)
    s = j.add(ev.ORDER_ENDING, order=1, by="operator", returned=None, short=goods[1:]).state()
    text = order_text(StationState(version=0, step=s.step, container=1, phase=s.phase, message=s.message,
                                   order=s.order))
    assert "1 packed · 0 of 3 still to come · **2 short** (not packed)" in text


def test_the_shelf_is_drawn_beside_the_crate_and_a_node_is_sent_only_when_it_changed():
    from smartpack.journal import schema as ev
    from smartpack.orders import ShelfConfig
    from smartpack.session import StationState
    from tests.helpers import Journal

    def shown(s) -> StationState:
        return StationState(version=s.seq, step=s.step, container=s.container, phase=s.phase, message=s.message,
                            item_name=s.item_name, measurement=s.measurement, placement=s.placement, order=s.order)

    cfg = dataclasses.replace(StationConfig(), shelf=ShelfConfig(slots=2))
    server = start_guarded_server("127.0.0.1", 0, "", ())
    try:
        view = StationView(server, cfg)
        j = Journal().capture(0).item(0, "rice", w_m=0.3, ok=False)
        s = j.add(ev.SHELF_DECISION, step=0, action="shelve", slot=1, reason="").state(cfg)
        view.draw(shown(s), None)
        assert view.nodes["/shelf/item_2"] and view._shelf["/shelf/item_2"].rgb == scene.SHELF_TARGET_RGB
        assert view._shelf["/shelf/slot_2_label"].text == "slot 2 · put it here"
        slot_1 = view.nodes["/shelf/slot_1"]
        s = j.add(ev.SHELVED, step=0, slot=1, name="rice", w_m=0.3, h_m=0.1, d_m=0.05).state(cfg)
        view.draw(shown(s), None)
        on_slot = view._shelf["/shelf/item_2"]
        assert on_slot.rgb == scene.SHELF_ITEM_RGB and on_slot.size_m[0] == 0.3
        assert view._shelf["/shelf/slot_2_label"].text == "slot 2"
        assert view.nodes["/shelf/slot_1"] is slot_1  # unchanged: not sent again
        item = view.nodes["/shelf/item_2"]
        view.draw(shown(j.item(1, "tea").state(cfg)), None)  # the next item planned: nothing on the shelf changed
        assert view.nodes["/shelf/item_2"] is item and view.nodes["/shelf/slot_1"] is slot_1
        view.set_config(dataclasses.replace(cfg, shelf=ShelfConfig(slots=0)))
        view.draw(shown(j.state(cfg)), None)
        assert not [n for n in view.nodes if n.startswith("/shelf/")]  # no slots: nothing drawn
    finally:
        server.stop()
