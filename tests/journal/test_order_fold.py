"""The fold's orders, crates and shelf moves, on journals written by hand (no cameras)."""

from __future__ import annotations

import dataclasses

from smartpack.journal import schema as ev
from smartpack.journal.fold import AWAIT_ITEM, NO_PLACEMENT, PLANNED
from smartpack.journal.order_folds import SHELVE
from smartpack.orders import ShelfConfig
from smartpack.station import StationConfig
from tests.helpers import Journal

SHELF = dataclasses.replace(StationConfig(), shelf=ShelfConfig(slots=2))
GOODS = [[0.2, 0.1, 0.05, "tea"], [0.3, 0.1, 0.05, "rice"], [0.25, 0.1, 0.05, "kimbap"]]


def placed(j: Journal, step: int, name: str, w_m: float) -> Journal:
    j.item(step, name, w_m=w_m).add(ev.SHELF_DECISION, step=step, action="place", slot=None, reason="")
    return j.add(ev.CONFIRM, step=step, container=1, name=name).capture(step + 1)


def shelved(j: Journal, step: int, name: str, w_m: float, slot: int) -> Journal:
    j.item(step, name, w_m=w_m, ok=False).add(ev.SHELF_DECISION, step=step, action="shelve", slot=slot, reason="")
    return j.add(ev.SHELVED, step=step, slot=slot, name=name, w_m=w_m, h_m=0.1, d_m=0.05)


def test_a_journal_with_no_order_events_is_one_order_nobody_gave():
    j = Journal().capture(0).item(0, "tea").add(ev.CONFIRM, step=0, container=1, name="tea").capture(1)
    s = j.add(ev.NEW_CONTAINER, closed=1, occupancy=0.01, items=1).state()
    o = s.order
    assert o.number == 1 and not o.known and o.slots == 0 and o.progress.items_placed == 1
    assert o.progress.crate_items == (1, 0) and s.closed[0].order == 1


def test_a_shelved_item_is_taken_into_the_crate_and_the_order_completes():
    j = Journal().add(ev.ORDER_STARTED, order="A-17", goods=GOODS).capture(0)
    placed(j, 0, "tea", 0.2)
    shelved(j, 1, "rice", 0.3, slot=1)
    s = j.state(SHELF)
    assert s.order.progress.shelf[1].name == "rice" and s.need_item and s.attempts[-1].outcome == "shelved"
    assert [g.name for g in s.order.progress.remaining()] == ["kimbap"]
    placed(j, 1, "kimbap", 0.25)
    j.add(ev.TAKE_FROM_SHELF, step=2, slot=1, name="rice")
    s = j.state(SHELF)
    assert s.item_name == "rice" and s.order.taking == 1 and s.order.closing  # every good arrived
    assert s.attempts[-1].shelf_slot == 1 and s.attempts[-1].seq == s.attempts[1].seq  # measured when it arrived
    j.add(ev.PLAN, step=2, container_frame=0, seed=0, planner="smart", ok=True, reason="", x_m=0.4, y_m=0.2,
          yaw_rad=0.0, h_thres_m=0.0, cost=-1.0, w_m=0.3, h_m=0.1, d_m=0.05, decision_s=0.01)
    s = j.add(ev.SHELF_DECISION, step=2, action="take", slot=1, reason="").state(SHELF)
    assert s.phase == PLANNED and s.status == "take the rice from shelf slot 2 and place it as shown, then confirm"
    s = j.add(ev.CONFIRM, step=2, container=1, name="rice").state(SHELF)
    assert s.order.progress.shelf == (None, None) and s.order.progress.items_placed == 3
    s = j.add(ev.ORDER_COMPLETE, order=1, crates=1, occupancy=0.05, items=3).state(SHELF)
    assert s.order.number == 2 and not s.order.known and s.container == 2 and s.placed == ()
    assert s.order.done[0].is_closed and s.closed[-1].order == 1 and "order 1 complete: 3 items in 1 crate" in s.message


def test_undo_takes_back_a_shelving_then_a_placement():
    j = Journal().add(ev.ORDER_STARTED, order="A", goods=GOODS).capture(0)
    placed(j, 0, "tea", 0.2)
    shelved(j, 1, "rice", 0.3, slot=0)
    s = j.add(ev.UNSHELVE, step=1, slot=0, name="rice").state(SHELF)
    assert s.order.progress.shelf == (None, None) and s.attempts[1].outcome == "undone"
    assert sorted(g.name for g in s.order.progress.remaining()) == ["kimbap", "rice"]  # it comes again
    assert s.message == "took the rice off shelf slot 1 (it comes again)"
    s = j.add(ev.UNDO, step=0, name="tea").state(SHELF)
    assert s.placed == () and s.order.progress.items_placed == 0 and len(s.order.progress.remaining()) == 3
    # A second unshelve has no shelving to take back: damage, and nothing changes.
    after = j.add(ev.UNSHELVE, step=1, slot=0, name="rice").state(SHELF)
    assert after.notes[-1].damage and after.order == s.order


def test_undo_of_a_take_puts_the_item_back_on_its_slot():
    j = Journal().capture(0)
    shelved(j, 0, "rice", 0.3, slot=1)
    j.add(ev.TAKE_FROM_SHELF, step=0, slot=1, name="rice")
    j.add(ev.PLAN, step=0, container_frame=0, seed=0, planner="smart", ok=True, reason="", x_m=0.4, y_m=0.2,
          yaw_rad=0.0, h_thres_m=0.0, cost=-1.0, w_m=0.3, h_m=0.1, d_m=0.05, decision_s=0.01)
    j.add(ev.CONFIRM, step=0, container=1, name="rice")
    assert j.state(SHELF).order.progress.shelf == (None, None)
    s = j.add(ev.UNDO, step=0, name="rice").state(SHELF)
    assert s.order.progress.shelf[1].name == "rice" and s.placed == () and s.order.progress.items_placed == 0


def test_a_cancelled_take_leaves_the_item_on_its_slot_and_order_ending_returns_the_held_item():
    j = Journal().capture(0)
    shelved(j, 0, "rice", 0.3, slot=0)
    j.add(ev.TAKE_FROM_SHELF, step=0, slot=0, name="rice")
    s = j.add(ev.TAKE_CANCELLED, step=0, slot=0).state(SHELF)
    assert s.order.taking is None and s.need_item and s.order.progress.shelf[0].name == "rice"
    assert s.message == "left the rice on shelf slot 1"  # Skip item on a take: the operator is told
    j.item(0, "tea")
    s = j.add(ev.ORDER_ENDING, order=1, by="operator", returned="tea").state(SHELF)
    assert s.order.ending and s.need_item and s.attempts[-1].outcome == "returned" and s.phase == AWAIT_ITEM
    assert "tea waits for the next order" in s.message
    # The shelf is not empty: the order cannot complete yet.
    after = j.add(ev.ORDER_COMPLETE, order=1, crates=0, occupancy=0.0, items=0).state(SHELF)
    assert after.notes[-1].damage and "still hold" in after.notes[-1].text and after.order.number == 1


def test_an_order_complete_says_the_goods_the_operator_skipped():
    j = Journal().add(ev.ORDER_STARTED, order="A", goods=GOODS).capture(0)
    placed(j, 0, "tea", 0.2)
    j.item(1, "rice", w_m=0.3).add(ev.SKIP, step=1, name="rice").capture(2)
    placed(j, 2, "kimbap", 0.25)
    s = j.add(ev.ORDER_COMPLETE, order=1, crates=1, occupancy=0.02, items=2).state(SHELF)
    assert s.order.done[0].skipped == 1
    assert "order 1 complete: 2 items in 1 crate, 1 skipped, not packed" in s.message


def test_a_known_order_ended_early_lists_its_goods_short_and_the_held_one_is_short_too():
    j = Journal().add(ev.ORDER_STARTED, order="A", goods=GOODS).capture(0)
    placed(j, 0, "tea", 0.2)
    j.item(1, "rice", w_m=0.3)
    s = j.add(ev.ORDER_ENDING, order=1, by="operator", returned=None, short=GOODS[1:]).state(SHELF)
    p = s.order.progress
    assert [g.name for g in p.short] == ["rice", "kimbap"] and p.remaining() == () and s.order.to_come() == ()
    assert s.attempts[-1].outcome == "short" and s.need_item and s.order.ending
    assert s.message == "order 1: no more goods (2 goods short, not packed)"
    s = j.add(ev.ORDER_COMPLETE, order=1, crates=1, occupancy=0.01, items=1).state(SHELF)
    assert s.order.done[0].items_placed == 1 and len(s.order.done[0].short) == 2
    assert "order 1 complete: 1 item in 1 crate, 2 goods short, not packed" in s.message
    # An order not known has no list to be short of: damage, and nothing changes.
    before = j.item(0, "tea").state(SHELF)
    after = j.add(ev.ORDER_ENDING, order=2, by="operator", returned=None, short=GOODS[:1]).state(SHELF)
    assert after.notes[-1].damage and after.order == before.order


def test_an_item_undone_after_its_given_order_ended_is_short():
    j = Journal().add(ev.ORDER_STARTED, order="A", goods=GOODS).capture(0)
    placed(j, 0, "tea", 0.2)
    shelved(j, 1, "rice", 0.3, slot=0)
    j.add(ev.ORDER_ENDING, order=1, by="operator", returned=None, short=GOODS[2:])
    s = j.add(ev.UNSHELVE, step=1, slot=0, name="rice", short=True).state(SHELF)
    assert [g.name for g in s.order.progress.short] == ["kimbap", "rice"] and s.order.progress.shelf == (None, None)
    assert s.message == "took the rice off shelf slot 1 (short, not packed: its order has ended)"
    s = j.add(ev.UNDO, step=0, name="tea", short=True).state(SHELF)
    assert [g.name for g in s.order.progress.short] == ["kimbap", "rice", "tea"] and s.order.progress.items_placed == 0
    assert s.message == "undid step 1 (tea) (short, not packed: its order has ended)" and s.order.to_come() == ()
    s = j.add(ev.ORDER_COMPLETE, order=1, crates=0, occupancy=0.0, items=0).state(SHELF)
    assert "3 goods short, not packed" in s.message


def test_to_come_matches_the_goods_by_name_before_size():
    j = Journal().add(ev.ORDER_STARTED, order="A", goods=[[0.2, 0.1, 0.05, "tea"], [0.21, 0.1, 0.05, "coffee"]])
    placed(j.capture(0), 0, "coffee", 0.2)  # measured at tea's size: by size it would take the tea
    s = j.state(SHELF)
    assert [g.name for g in s.order.to_come()] == ["tea"]
    assert [g.name for g in s.order.progress.remaining()] == ["coffee"]


def test_a_new_crate_decision_and_a_shelving_onto_a_taken_slot():
    j = Journal().capture(0)
    j.item(0, "tray", ok=False).add(ev.SHELF_DECISION, step=0, action="new_crate", slot=None,
                                    reason="fits nowhere in this crate and the shelf is full")
    s = j.state(SHELF)
    assert s.phase == NO_PLACEMENT and "press New container" in s.message
    shelved(j, 0, "rice", 0.3, slot=0)
    j.item(0, "tea", ok=False).add(ev.SHELF_DECISION, step=0, action="shelve", slot=0, reason="")
    assert j.state(SHELF).phase == SHELVE
    after = j.add(ev.SHELVED, step=0, slot=0, name="tea", w_m=0.2, h_m=0.1, d_m=0.05).state(SHELF)
    assert after.notes[-1].damage and "already holds rice" in after.notes[-1].text
