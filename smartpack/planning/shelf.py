"""Place now or wait on the shelf: the staging shelf's decisions, for any planner.

For the item in the picker (``decide_held``): place it now where the planner proposes, put it on
a free shelf slot, or close the crate (it fits nowhere and cannot wait; it is then the first item
of the next crate). With ``swap``, when it fits nowhere and the shelf is full, a shelf item that
fits goes in first (``take``: its slot is then free for the held item, which is decided again).

After every placement, and when the order ends (``decide_take``): which shelf
item goes in next and where, a new crate when shelf items remain at the order's end and none fits,
or nothing.

The rule (``ShelfRule``): a placement is *poor* when the empty volume it traps under the item
(between the height map and the item's bottom, over its footprint) is more than
``ShelfRule.waste_share`` of the item's own volume. A held item whose best placement is poor waits
on a free slot, if its footprint fits one; one with no placement waits too, or closes the crate
when no slot is free. A shelf item is taken as soon as its placement is not poor (the largest such
first); at the order's end every shelf item is taken wherever it fits, the largest first. The
default share is infinite: an item waits only when it fits nowhere, and goes in as soon as it fits
(on the tuning assortments, finite shares took as many crates with more shelf moves).

Goods kept to choose from (``ShelfConfig.keep`` = K, at most the slots less one): while fewer than K
items are on the shelf, a held item that fits a slot waits there even when it fits the crate (not
the last good of a known order: nothing comes to choose against). Then
a held item goes in only when no shelf item that fits the crate is larger; else it waits on the
free slot and the largest shelf item that fits goes in (``decide_take`` takes one whenever more
than K are on the shelf). So each placement is the largest that fits of up to K + 1 goods, and the
smallest wait for the gaps the crate keeps at its end (largest first, as a packer sorts by hand).

What the planner is told: ``knowledge`` is what is known of the order's goods that have not yet
arrived; told the order, the planner is also told the other shelf items (they are still to come
for the crate).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from smartpack.domain import Item, Placement
from smartpack.heightmap import HeightMap
from smartpack.orders import ShelfConfig, fits_shelf
from smartpack.planning.knowledge import Knowledge

ACTIONS = ("place", "shelve", "new_crate", "take")
NOTHING = Knowledge()  # the default knowledge: nothing known of the goods to come


@dataclass(frozen=True)
class ShelfRule:
    """When a placement is poor enough to wait (module docstring)."""

    # inf: an item waits only when it fits nowhere, and a shelf item goes in as soon as it fits. Chosen on
    # the tuning assortments only (docs/benchmarks.md, "Orders and the staging shelf"): 0.1, 0.25 and 0.5
    # took as many crates as inf, within the noise, with 1.3-2.1 times its shelf moves.
    waste_share: float = math.inf


@dataclass(frozen=True)
class ShelfDecision:
    """What to do next: ``action`` is one of ``ACTIONS``.

    - ``place``: put the held item at ``placement``.
    - ``shelve``: put the held item on shelf ``slot`` (from 0).
    - ``take``: take the item on shelf ``slot`` and put it at ``placement``.
    - ``new_crate``: close the crate and open the next.
    """

    action: str
    slot: int | None = None
    placement: Placement | None = None
    reason: str = ""

    def __post_init__(self) -> None:
        if self.action not in ACTIONS:
            raise ValueError(f"shelf decision: action must be one of {', '.join(ACTIONS)}, got {self.action!r}")
        if (self.action in ("shelve", "take")) != (self.slot is not None):
            raise ValueError(f"shelf decision: {self.action} {'needs' if self.slot is None else 'takes no'} slot")
        if (self.action in ("place", "take")) != (self.placement is not None):
            raise ValueError(f"shelf decision: {self.action} {'needs' if self.placement is None else 'takes no'} "
                             "placement")


def waste_under_m3(hm: HeightMap, placement: Placement) -> float:
    """Empty volume between the height map and the bottom of the item at ``placement``, m^3.

    The bottom is the highest cell under the item's footprint (where it comes to rest); the cells
    are those whose centres lie under the footprint (container frame).
    """
    sx, sy = placement.footprint_m
    r = hm.resolution_m
    rows, cols = hm.shape
    j0 = max(math.ceil((placement.x_m - sx / 2) / r - 0.5 - 1e-9), 0)
    j1 = min(math.floor((placement.x_m + sx / 2) / r - 0.5 + 1e-9), cols - 1)
    i0 = max(math.ceil((placement.y_m - sy / 2) / r - 0.5 - 1e-9), 0)
    i1 = min(math.floor((placement.y_m + sy / 2) / r - 0.5 + 1e-9), rows - 1)
    if j1 < j0 or i1 < i0:
        return 0.0
    under = np.asarray(hm.heights_m[i0 : i1 + 1, j0 : j1 + 1], dtype=np.float64)
    return float((under.max() - under).sum() * r * r)


def waste_share(hm: HeightMap, item: Item, placement: Placement) -> float:
    """``waste_under_m3`` over the item's volume."""
    return waste_under_m3(hm, placement) / (item.w_m * item.h_m * item.d_m)


def decide_held(
    hm: HeightMap, held: Item, shelf: Sequence[Item | None], plan: Callable[..., Placement], planning,
    shelf_config: ShelfConfig, knowledge: Knowledge = NOTHING, rng=None, rule: ShelfRule = ShelfRule(),
    *, told_order: bool | None = None, swap: bool = False,
) -> ShelfDecision:
    """Place, shelve or close the crate for the item in the picker (module docstring).

    Returns ``place`` (at ``placement``), ``shelve`` (on ``slot``), ``new_crate`` (close the crate;
    the held item is then decided again in the next one) or, only with ``swap``, ``take``: the held
    item fits nowhere and the shelf is full, so the item on ``slot`` goes in at ``placement`` first
    and the held item is decided again (its slot is free now). ``pack_order`` swaps; a caller that
    cannot carry out a ``take`` while an item is held leaves ``swap`` off and gets ``new_crate``.

    Args:
        hm: the open crate's height map.
        held: the item in the picker.
        shelf: what each slot holds (None: free), ``OrderProgress.shelf``.
        plan: a planner, ``plan(hm, item, planning, rng=, goods=)``.
        planning: the ``PlanningConfig``.
        shelf_config: the shelf (which items fit a slot).
        knowledge: what is known of the order's goods not yet arrived, the held item not among them
            (``Knowledge.order(progress.remaining()).without([held])`` before the held item is
            recorded), an assortment, or nothing.
        told_order: True: ``knowledge`` is an order even when it is empty (the last item of a
            known order: the planner is then told the shelf's items). Default: ``knowledge.kind``.
    """
    known = told_order if told_order is not None else knowledge.kind == "order"
    on_shelf = [it for it in shelf if it is not None]
    free = [k for k, it in enumerate(shelf) if it is None]
    can_wait = bool(free) and fits_shelf(held, shelf_config)
    keep = shelf_config.keep
    last = known and not knowledge.goods  # the known order's last good: nothing comes to choose against
    if keep and can_wait and not last:  # the held item waits whether or not it fits: no plan of its own needed
        if len(on_shelf) < keep:
            return ShelfDecision("shelve", free[0], None,
                                 f"kept on the shelf to choose from, {len(on_shelf) + 1} of {keep}")
        larger = _best_take(hm, shelf, plan, planning, rng, lambda share: share <= rule.waste_share)  # decide_take's
        if larger is not None and _volume(shelf[larger[0]]) > _volume(held) + 1e-12:
            k = larger[0]
            return ShelfDecision("shelve", free[0], None,
                                 f"the {shelf[k].name or 'item'} on slot {k + 1} is larger and fits: it goes in first")
    goods = Knowledge.order((*knowledge.goods, *on_shelf)) if known else knowledge
    p = plan(hm, held, planning, rng=rng, goods=goods)
    if not p:
        if can_wait:
            return ShelfDecision("shelve", free[0], None, f"fits nowhere now ({p.reason}): waits on the shelf")
        if swap and not free and fits_shelf(held, shelf_config):
            first = _best_take(hm, shelf, plan, planning, rng, lambda share: True)
            if first is not None:  # a shelf item placed now frees its slot for the held item: the crate stays open
                k, q, share = first
                return ShelfDecision("take", k, q, f"the held item fits nowhere and the shelf is full: slot {k + 1}'s "
                                     f"item goes in first ({100 * share:.0f}% of its volume empty under it)")
        why = "the shelf is full" if free == [] and shelf else "it does not fit the shelf" if shelf else "no shelf"
        return ShelfDecision("new_crate", None, None, f"fits nowhere in this crate ({p.reason}) and {why}")
    share = waste_share(hm, held, p)
    if share > rule.waste_share and can_wait:
        return ShelfDecision("shelve", free[0], None,
                             f"its best placement leaves {100 * share:.0f}% of its volume empty under it")
    return ShelfDecision("place", None, p, f"{100 * share:.0f}% of its volume empty under it")


def decide_take(
    hm: HeightMap, shelf: Sequence[Item | None], plan: Callable[..., Placement], planning,
    knowledge: Knowledge = NOTHING, order_ending: bool = False, rng=None, rule: ShelfRule = ShelfRule(),
    *, told_order: bool | None = None, keep: int = 0,
) -> ShelfDecision | None:
    """The shelf item to take next and where it goes, a new crate, or None (module docstring).

    Each shelf item is first planned told nothing (cheap); the one taken is planned again with what
    is known (``knowledge`` and the other shelf items), and that placement is returned.

    Args:
        order_ending: every good of the order has arrived: the shelf must be emptied.
        keep: ``ShelfConfig.keep``: until the order ends, no item is taken while at most this many are
            on the shelf.
        (the others as ``decide_held``)
    """
    known = told_order if told_order is not None else knowledge.kind == "order"
    slots = [k for k, it in enumerate(shelf) if it is not None]
    if not slots or (len(slots) <= keep and not order_ending):
        return None
    best = _best_take(hm, shelf, plan, planning, rng, lambda share: order_ending or share <= rule.waste_share)
    if best is None:
        if order_ending:
            return ShelfDecision("new_crate", None, None,
                                 f"the order ends and no shelf item fits this crate ({len(slots)} on the shelf)")
        return None
    k, p, share = best
    item = shelf[k]
    others = [shelf[j] for j in slots if j != k]
    goods = Knowledge.order((*knowledge.goods, *others)) if known else knowledge
    if goods:
        q = plan(hm, item, planning, rng=rng, goods=goods)
        if q:
            p, share = q, waste_share(hm, item, q)
    return ShelfDecision("take", k, p, f"{100 * share:.0f}% of its volume empty under it")


def _best_take(hm, shelf, plan, planning, rng, good) -> tuple[int, Placement, float] | None:
    """(slot, placement, waste share) of the largest shelf item whose placement (told nothing) is ``good``
    (a test of its waste share); the lowest slot on a tie; None when none is."""
    best = None
    for k, it in enumerate(shelf):
        if it is None:
            continue
        p = plan(hm, it, planning, rng=rng, goods=NOTHING)
        if not p:
            continue
        share = waste_share(hm, it, p)
        volume = _volume(it)
        if good(share) and (best is None or volume > best[0] + 1e-12):
            best = (volume, k, p, share)
    return None if best is None else best[1:]


def _volume(item: Item) -> float:
    return item.w_m * item.h_m * item.d_m
