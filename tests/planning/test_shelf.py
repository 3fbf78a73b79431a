"""The staging shelf's decisions (``smartpack.planning.shelf``)."""

from __future__ import annotations

import numpy as np
import pytest

from smartpack.domain import Item, Placement
from smartpack.heightmap import HeightMap
from smartpack.orders import ShelfConfig
from smartpack.planning import get_planner
from smartpack.planning.knowledge import Knowledge
from smartpack.planning.shelf import ShelfDecision, ShelfRule, decide_held, decide_take, waste_under_m3
from smartpack.station import PlanningConfig

CRATE = (0.6, 0.4, 0.3)
R = 0.002
PLANNING = PlanningConfig(margin_m=0.0)
SMART = get_planner("smart")


def heightmap(heights=None) -> HeightMap:
    h = np.zeros((200, 300), np.float32) if heights is None else heights
    return HeightMap(h, R, CRATE)


def test_waste_under_counts_the_gap_below_the_item():
    h = np.zeros((200, 300), np.float32)
    h[:50, :50] = 0.1  # a 100 x 100 mm block 100 mm high in the corner
    p = Placement(0.1, 0.05, 0.0, 0.1, 0.0, 0.2, 0.1, 0.05)  # a 200 x 100 footprint, half over the block
    assert waste_under_m3(heightmap(h), p) == pytest.approx(0.1 * 0.1 * 0.1, rel=0.02)
    assert waste_under_m3(heightmap(), p) == 0.0


def test_decision_values_are_checked():
    with pytest.raises(ValueError, match="action"):
        ShelfDecision("drop")
    with pytest.raises(ValueError, match="needs slot"):
        ShelfDecision("shelve")
    with pytest.raises(ValueError, match="needs placement"):
        ShelfDecision("place")


def test_held_item_is_placed_on_an_empty_floor():
    d = decide_held(heightmap(), Item(0.2, 0.1, 0.1), (None,), SMART, PLANNING, ShelfConfig(1))
    assert d.action == "place" and d.placement and d.slot is None


def test_held_item_that_fits_nowhere_waits_or_closes_the_crate():
    full = heightmap(np.full((200, 300), 0.25, np.float32))
    tall = Item(0.2, 0.1, 0.1, name="tall")
    assert decide_held(full, tall, (None, None), SMART, PLANNING, ShelfConfig(2)).action == "shelve"
    d = decide_held(full, tall, (), SMART, PLANNING, ShelfConfig(0))
    assert d.action == "new_crate" and "no shelf" in d.reason
    d = decide_held(full, tall, (Item(0.1, 0.1, 0.1),), SMART, PLANNING, ShelfConfig(1))
    assert d.action == "new_crate" and "full" in d.reason  # the shelf item fits nowhere either
    big = Item(0.5, 0.35, 0.1)
    assert decide_held(full, big, (None,), SMART, PLANNING, ShelfConfig(1)).action == "new_crate"  # not on a slot


def test_full_shelf_makes_room_with_a_shelf_item_that_fits():
    h = np.full((200, 300), 0.25, np.float32)
    h[:, :100] = 0.0  # room at the -x end, 200 mm wide
    tall = Item(0.35, 0.3, 0.29, name="tall")  # fits nowhere
    flat = Item(0.2, 0.15, 0.03, name="flat")
    d = decide_held(heightmap(h), tall, (flat,), SMART, PLANNING, ShelfConfig(1), swap=True)
    assert d.action == "take" and d.slot == 0 and d.placement
    d = decide_held(heightmap(h), tall, (flat,), SMART, PLANNING, ShelfConfig(1))  # no swap: the crate closes
    assert d.action == "new_crate" and "full" in d.reason


def test_poor_placement_waits_when_a_slot_is_free():
    h = np.zeros((200, 300), np.float32)
    h[:, :150] = 0.2  # a step: the item's placements either bridge it or sit in the trench
    h[:, 150:] = 0.02
    h[:, 160:] = 0.18
    item = Item(0.45, 0.38, 0.05)  # larger than the trench: it rests on the step, trapping the trench
    d = decide_held(heightmap(h), item, (None,), SMART, PLANNING, ShelfConfig(1, (0.5, 0.4)), rule=ShelfRule(0.1))
    assert d.action == "shelve" and d.slot == 0 and "empty under it" in d.reason
    d = decide_held(heightmap(h), item, (None,), SMART, PLANNING, ShelfConfig(1, (0.5, 0.4)), rule=ShelfRule(10.0))
    assert d.action == "place"


def test_take_good_shelf_items_and_empty_the_shelf_at_the_order_end():
    flat = Item(0.2, 0.15, 0.03, name="flat")
    assert decide_take(heightmap(), (None, None), SMART, PLANNING) is None
    d = decide_take(heightmap(), (None, flat), SMART, PLANNING, Knowledge.order([flat]))
    assert d.action == "take" and d.slot == 1 and d.placement
    full = heightmap(np.full((200, 300), 0.29, np.float32))
    assert decide_take(full, (flat,), SMART, PLANNING) is None
    d = decide_take(full, (flat,), SMART, PLANNING, order_ending=True)
    assert d.action == "new_crate" and "order ends" in d.reason


def test_largest_shelf_item_goes_first():
    small, large = Item(0.1, 0.1, 0.05, name="s"), Item(0.3, 0.2, 0.1, name="l")
    d = decide_take(heightmap(), (small, large), SMART, PLANNING)
    assert d.action == "take" and d.slot == 1


def test_kept_goods_wait_until_the_shelf_holds_keep_of_them():
    keep2 = ShelfConfig(3, keep=2)
    small, held = Item(0.1, 0.1, 0.1, name="small"), Item(0.2, 0.1, 0.1, name="held")
    d = decide_held(heightmap(), held, (None, None, None), SMART, PLANNING, keep2)
    assert d.action == "shelve" and d.slot == 0 and "choose from, 1 of 2" in d.reason  # it fits, and waits
    d = decide_held(heightmap(), held, (small, None, None), SMART, PLANNING, keep2)
    assert d.action == "shelve" and d.slot == 1
    # keep reached: the held item goes in when no shelf item that fits is larger
    assert decide_held(heightmap(), held, (small, small, None), SMART, PLANNING, keep2).action == "place"
    assert decide_held(heightmap(), held, (small, small, None), SMART, PLANNING, ShelfConfig(3)).action == "place"
    # the last good of a known order: nothing comes to choose against, it goes in
    last = decide_held(heightmap(), held, (None, None, None), SMART, PLANNING, keep2, Knowledge.order(()),
                       told_order=True)
    assert last.action == "place"
    more = decide_held(heightmap(), held, (None, None, None), SMART, PLANNING, keep2, Knowledge.order((small,)))
    assert more.action == "shelve"


def test_a_larger_kept_good_goes_in_first_and_the_held_one_waits():
    keep2 = ShelfConfig(3, keep=2)
    small, large = Item(0.1, 0.1, 0.1, name="small"), Item(0.3, 0.2, 0.1, name="large")
    d = decide_held(heightmap(), small, (large, small, None), SMART, PLANNING, keep2)
    assert d.action == "shelve" and d.slot == 2 and "the large on slot 1 is larger" in d.reason
    shelf = (large, small, small)  # the held item on slot 3: more than keep on the shelf, the largest goes in
    d = decide_take(heightmap(), shelf, SMART, PLANNING, keep=2)
    assert d.action == "take" and d.slot == 0 and d.placement
    assert decide_take(heightmap(), (None, small, small), SMART, PLANNING, keep=2) is None  # keep: they wait
    d = decide_take(heightmap(), (None, small, small), SMART, PLANNING, order_ending=True, keep=2)
    assert d.action == "take"  # the order ends: the shelf is emptied
    # a larger shelf item that fits nowhere does not hold the held item back
    low = np.zeros((200, 300), np.float32)
    low[:, 60:] = 0.25  # 120 mm of floor along x = 0: a 300 x 200 mm good finds no room, a 100 x 100 one does
    d = decide_held(heightmap(low), small, (large, small, None), SMART, PLANNING, keep2)
    assert d.action == "place"


def test_keep_leaves_a_slot_free_for_the_item_in_the_picker():
    with pytest.raises(ValueError, match="keep must be below slots"):
        ShelfConfig(2, keep=2)
    with pytest.raises(ValueError, match="keep must be a whole number"):
        ShelfConfig(3, keep=-1)
    with pytest.raises(ValueError, match="keep must be a whole number"):
        ShelfConfig(3, keep=True)
    assert ShelfConfig(0).keep == 0 and ShelfConfig(3, keep=2).keep == 2
