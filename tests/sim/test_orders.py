"""Whole orders with the staging shelf in simulation (``smartpack.sim.orders``)."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from smartpack.domain import Item
from smartpack.orders import Order, ShelfConfig
from smartpack.planning.knowledge import Knowledge
from smartpack.sim.assortments import tuning_set
from smartpack.sim.orders import (
    assortment_orders,
    catalog_orders,
    check_fits_empty_crate,
    empty_crate_map,
    pack_crate_at_a_time,
    pack_order,
    summarise_orders,
)
from smartpack.sim.packing import station_for
from smartpack.sim.world import SimulatedOperator
from smartpack.station import StationConfig

CRATE = (0.6, 0.4, 0.3)
CONFIG = station_for(StationConfig(), margin_m=0.005)
OPERATOR = SimulatedOperator(0.003, math.radians(3))


def sizes(items) -> Counter:
    return Counter(tuple(sorted(round(v, 6) for v in (it.w_m, it.h_m, it.d_m))) for it in items)


def box_sizes(result) -> Counter:
    return Counter(tuple(sorted(round(v, 6) for v in (b.sx_m, b.sy_m, b.sz_m))) for c in result.boxes for b in c)


def check_every_good_packed_once(order: Order, r) -> None:
    assert r.items_placed == r.items == len(order.items)
    assert box_sizes(r) == sizes(order.items)  # each good in exactly one crate, none twice
    assert r.progress.is_closed and r.progress.may_close_order()
    assert sum(r.crate_items) == len(order.items) and all(n > 0 for n in r.crate_items)
    assert r.crates >= r.lower_bound_crates


def _good(a_mm: int, b_mm: int, d_mm: int) -> Item:
    return Item(max(a_mm, b_mm) / 1e3, min(a_mm, b_mm) / 1e3, d_mm / 1e3, 0.0, f"{a_mm}x{b_mm}x{d_mm}")


goods = st.tuples(st.integers(40, 300), st.integers(40, 200), st.integers(20, 280)).map(lambda s: _good(*s))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(items=st.lists(goods, min_size=1, max_size=24), slots=st.integers(0, 5), told=st.booleans(),
       waste=st.sampled_from([0.0, 0.25, 1.0, math.inf]), seed=st.integers(0, 2**16), keep=st.integers(0, 4))
@example(items=[_good(*s) for s in [(167, 190, 124), (40, 85, 183), (83, 123, 139), (261, 52, 48), (56, 123, 177),
                                     (100, 133, 187), (127, 143, 248), (203, 105, 20), (70, 99, 253), (75, 103, 263),
                                     (285, 131, 38)]],
         slots=2, told=False, waste=0.0, seed=3286, keep=0)  # the last take comes to rest 1 mm above H_max
@example(items=[_good(294, 126, 173)] * 13, slots=1, told=False, waste=0.25, seed=23004, keep=0)  # a take, then the
# next arrival of the same good closes the crate: not a take that closed it
def test_no_good_lost_or_packed_twice(items, slots, told, waste, seed, keep):
    """Random orders, shelf sizes and rules (which give different decision sequences; ``keep`` below the
    slots): every good ends in exactly one crate and the shelf is empty when the order closes."""
    from smartpack.planning.shelf import ShelfRule

    order = Order("o", tuple(items))
    shelf = ShelfConfig(slots, (0.3, 0.2), keep=min(keep, max(slots - 1, 0)))
    r = pack_order(order, CONFIG, "smart", shelf=shelf, operator=OPERATOR,
                   sensing="ideal", rng=seed, knowledge="order" if told else Knowledge(), rule=ShelfRule(waste))
    check_every_good_packed_once(order, r)
    actions = Counter(m.action for m in r.moves)
    # A take whose item came to rest above H_max closes the crate and leaves the item on its slot: the log
    # holds that take, then the new_crate naming the slot, and the take from that slot in the next crate.
    closed_by_take = [(k, m) for k, m in enumerate(r.moves) if m.action == "new_crate" and m.slot is not None]
    for k, m in closed_by_take:
        assert r.moves[k - 1].action == "take" and r.moves[k - 1].slot == m.slot and m.reason.startswith("placed:")
        again = next(n for n in r.moves[k + 1:] if n.slot == m.slot)
        assert again.action == "take" and again.name == m.name and again.crate == m.crate + 1
    assert actions["shelve"] + actions["take"] - len(closed_by_take) == r.shelf_moves  # the log holds every move...
    assert actions["new_crate"] == r.crates - 1  # ...and says why each crate closed
    assert [m.crate for m in r.moves] == sorted(m.crate for m in r.moves)
    if slots == 0:
        assert r.shelf_moves == 0


@pytest.mark.parametrize("told", ["none", "order"])
def test_zero_slots_is_crate_at_a_time(told):
    """With no shelf, an order takes exactly the crates that pack_container crate after crate takes, with
    the same placement-error draws (and, told the order, the same lookahead)."""
    orders = catalog_orders(3, 5, CRATE, crates=(1, 3)) if told == "none" else catalog_orders(1, 6, CRATE, (1, 1.5))
    knowledge = Knowledge() if told == "none" else "order"
    for order in orders:
        r = pack_order(order, CONFIG, "smart", operator=OPERATOR, sensing="ideal", rng=1, knowledge=knowledge)
        ref = pack_crate_at_a_time(order, CONFIG, "smart", operator=OPERATOR, sensing="ideal", rng=1,
                                   knowledge=knowledge)
        check_every_good_packed_once(order, r)
        assert r.crate_items == tuple(c.items_placed for c in ref)
        assert r.crate_occupancy == pytest.approx([c.occupancy for c in ref])


def test_simulated_orders_are_seeded_and_sized_in_crates():
    a, b = catalog_orders(4, 3, CRATE), catalog_orders(4, 3, CRATE)
    assert a == b and len(a) == 4
    crate = CRATE[0] * CRATE[1] * CRATE[2]
    for o in a:
        v = o.volume_m3 / crate
        assert 1 <= v <= 6 + 0.2 and v - o.items[-1].w_m * o.items[-1].h_m * o.items[-1].d_m / crate < 6
    w = tuning_set()[0]
    orders = assortment_orders(w.assortment, 3, 0, CRATE)
    assert all(1 <= o.volume_m3 / crate for o in orders) and orders[0].name.startswith(w.assortment.name)


def test_an_item_too_large_for_an_empty_crate_with_its_margin_is_bad_input():
    order = Order("o", (Item(0.598, 0.3, 0.1, 0.0, "tray"),))
    with pytest.raises(ValueError, match="tray.*does not fit an empty 600 x 400 x 300 mm crate with a 5 mm margin"):
        pack_order(order, CONFIG, sensing="ideal")


@pytest.mark.rendering  # empty_crate_map renders the empty crate inside the library
def test_a_good_within_the_floor_reading_of_h_max_is_bad_input_when_rendered():
    # The rendered floor reads a few mm high, so a 298 mm good under a 300 mm H_max fits nowhere: refused before
    # packing, not found by an empty crate that cannot take it halfway through a run.
    empty = empty_crate_map(CONFIG, "rendered")
    assert 0 < float(empty.heights_m.max()) < 0.01
    tall = Item(0.1, 0.1, 0.298, 0.0, "juice")
    with pytest.raises(ValueError, match=r"item 2 \(juice, .*\) fits nowhere in an empty .* as its camera sees it"):
        check_fits_empty_crate([Item(0.1, 0.1, 0.1), tall], CONFIG, empty)
    check_fits_empty_crate([tall], CONFIG, empty_crate_map(CONFIG, "ideal"))  # the exact floor is 0: it fits
    check_fits_empty_crate([Item(0.1, 0.1, 0.285)], CONFIG, empty)
    with pytest.raises(ValueError, match="fits nowhere"):
        pack_order(Order("o", (tall,)), CONFIG, sensing="rendered")
    assert float(empty_crate_map(CONFIG, "ideal").heights_m.max()) == 0.0


def test_summary_keys():
    order = Order("o", (Item(0.2, 0.2, 0.2), Item(0.2, 0.2, 0.2)))
    r = pack_order(order, CONFIG, "dbl", shelf=ShelfConfig(2), sensing="ideal", rng=0)
    s = summarise_orders([r])
    assert set(s) == {"orders", "items", "items_placed", "crates_mean", "lower_bound_mean",
                      "occupancy_closed_mean", "decision_ms_median"}
    assert s["items_placed"] == 2 and s["crates_mean"] == 1 and math.isnan(s["occupancy_closed_mean"])
    assert len(r.decision_s) == 2 and np.isfinite(s["decision_ms_median"])


@pytest.mark.rendering  # pack_order renders the crate inside the library
def test_rendered_sensing_packs_every_good():
    order = Order("r", tuple(Item(0.2, 0.15, 0.1, 0.0, f"box{k}") for k in range(5)))
    r = pack_order(order, CONFIG, "smart", shelf=ShelfConfig(1), operator=OPERATOR, sensing="rendered", rng=2,
                   knowledge=Knowledge())
    check_every_good_packed_once(order, r)
