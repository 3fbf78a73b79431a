"""What the station plans with during an order, from the journal's state: shared by the live cycle and replay.

The live ``PackingCycle`` and ``replay`` both call these with the fold's ``SessionState`` at the
decision, so a replayed decision is made on what the live one was: the same knowledge, the same
shelf, the same "the order ends" (``smartpack.planning.shelf`` makes the decisions).
"""

from __future__ import annotations

from collections.abc import Callable

from smartpack.domain import Item, Placement
from smartpack.heightmap import HeightMap
from smartpack.journal.fold import SessionState
from smartpack.planning.knowledge import Knowledge
from smartpack.planning.shelf import ShelfDecision, decide_held, decide_take


def told(state: SessionState, session_knowledge: Knowledge, item: Item | None = None) -> Knowledge:
    """What the planner is told of the goods to come when ``item`` is planned (None: a shelf item).

    A known order: its goods that have not arrived, less ``item`` when it is the held arrival. Else
    the session's knowledge less the open crate's items and ``item`` (an assortment is as it is).
    """
    o = state.order
    if o.known:
        rest = Knowledge.order(o.progress.remaining())
        return rest.without([item]) if item is not None and o.taking is None else rest
    return session_knowledge.without([*state.placed, *([item] if item is not None else [])])


def plan_held(state: SessionState, hm: HeightMap, item: Item, plan: Callable[..., Placement],
              session_knowledge: Knowledge, rng) -> tuple[Placement, ShelfDecision | None]:
    """The plan for the held ``item``: the planner's alone with no shelf, else the shelf's decision
    (``decide_held``) with its placement (``Placement.none`` when it places nothing)."""
    cfg, o = state.config, state.order
    knowledge = told(state, session_knowledge, item)
    if not o.slots:
        return plan(hm, item, cfg.planning, rng=rng, goods=knowledge), None
    d = decide_held(hm, item, o.progress.shelf, plan, cfg.planning, cfg.shelf, knowledge, rng=rng,
                    told_order=o.known or None)
    return d.placement or Placement.none(d.reason, item), d


def plan_take(state: SessionState, hm: HeightMap, plan: Callable[..., Placement], session_knowledge: Knowledge,
              rng) -> ShelfDecision | None:
    """The shelf item to take next and where (``decide_take``), a new crate at the order's end, or None."""
    cfg, o = state.config, state.order
    if not o.progress.on_shelf():
        return None
    return decide_take(hm, o.progress.shelf, plan, cfg.planning, told(state, session_knowledge), o.closing, rng=rng,
                       told_order=o.known or None, keep=cfg.shelf.keep)
