"""The fold's order and shelf transitions: orders, crates, the staging shelf and Undo of a shelf move.

Registered in ``fold.FOLDS`` (the order and shelf events) and ``fold.AFTER`` (what a confirm, skip,
undo or new container also does to the order). The rules of an order are
``smartpack.orders.OrderProgress``'s: every transition here steps it through its own methods (an
invalid one, e.g. a good put on an occupied slot, raises ValueError and the event is a damage note).

A journal without order events (every journal before them) folds to one order that nobody told the
station, whose crates are its containers, with no shelf: what it folded to before.
"""

from __future__ import annotations

import math
from dataclasses import replace

from smartpack.domain import Item
from smartpack.journal import schema as ev
from smartpack.journal.fold import (
    AWAIT_ITEM,
    NO_PLACEMENT,
    PLANNED,
    ClosedContainer,
    Damaged,
    SessionState,
    _after_command,
    _cycle_step,
    _integer,
    _last_attempt,
    _number,
    _settle,
    _text,
    _where,
    also_folds,
    folds,
)
from smartpack.journal.order_state import Move, OrderState

SHELVE = "shelve"  # the held item is to go on a shelf slot: waiting for "Confirm on shelf"
SHORT_AFTER_UNDO = "(short, not packed: its order has ended)"  # an item undone after its given order ended
ACTIONS = ("place", "shelve", "new_crate", "take")  # smartpack.planning.shelf.ACTIONS, as the journal spells them


def _at(values: tuple, k: int, value) -> tuple:
    return (*values[:k], value, *values[k + 1:])


def _slot(rec: dict, state: SessionState, key: str = "slot") -> int:
    slot = _integer(rec, key)
    if not 0 <= slot < state.order.slots:
        raise Damaged(f"{_where(rec)} {key} must be a shelf slot 0-{state.order.slots - 1}, got {slot}")
    return slot


def _held_good(state: SessionState) -> Item | None:
    """The held item as the order counts it (measured size and name); None when it was not measured."""
    m = state.measurement
    if m is not None and m and all(math.isfinite(v) and v > 0 for v in (m.w_m, m.h_m, m.d_m)):
        return Item(m.w_m, m.h_m, m.d_m, name=state.item_name)
    p = state.placement
    if p:
        return Item(p.w_m, p.h_m, p.d_m, name=state.item_name)
    return None


def parse_order_goods(value, rec: dict) -> tuple[Item, ...]:
    """``order_started``'s ``goods``: ``[w_m, h_m, d_m, name]`` lists (the name optional)."""
    try:
        return tuple(Item(float(g[0]), float(g[1]), float(g[2]), name=str(g[3]) if len(g) > 3 else "")
                     for g in value)
    except (TypeError, ValueError, IndexError) as exc:
        raise Damaged(f"{_where(rec)} goods must be [w_m, h_m, d_m, name] lists or null ({exc})") from None


def shelf_decided(state: SessionState):
    """(action, slot) when the last event folded was a ``shelf_decision``, else None (replay compares it)."""
    o = state.order
    return (o.decision, o.decision_slot) if o.decision_seq is not None and o.decision_seq == state.seq else None


@folds(ev.ORDER_STARTED)
def _order_started(state: SessionState, rec: dict) -> SessionState:
    """The open order named, and its goods where the station was told them; before any of its goods arrived."""
    o = state.order
    if o.ops or o.moves:
        raise Damaged(f"{_where(rec)} after goods of order {o.number} were packed")
    goods = rec.get("goods")
    known = None if goods is None else parse_order_goods(goods, rec)
    order = OrderState.start(o.number, o.slots, o.first_container, known, _text(rec, "order"), o.done)
    return replace(state, order=order)


@folds(ev.SHELF_DECISION)
def _shelf_decision(state: SessionState, rec: dict) -> SessionState:
    action, slot = _text(rec, "action"), rec.get("slot")
    if action not in ACTIONS:
        raise Damaged(f"{_where(rec)} action must be one of {', '.join(ACTIONS)}, got {action!r}")
    if action in ("shelve", "take"):
        slot = _slot(rec, state)
    if action != "new_crate" and not state.attempt_open:
        raise Damaged(f"{_where(rec)} {action} with no held item")
    name = state.item_name or "item"
    o = replace(state.order, decision=action, decision_slot=slot, decision_seq=rec["seq"])
    if action == "shelve":
        why = _text(rec, "reason")  # the operator is asked to shelve a good that may fit: say why
        status = f"put the {name} on shelf slot {slot + 1}, then Confirm on shelf" + (f" ({why})" if why else "")
        return _settle(replace(state, order=o), phase=SHELVE, placement=None, status=status)
    if action == "new_crate":
        reason = _text(rec, "reason") or "it fits nowhere in this crate"
        return _settle(replace(state, order=o), phase=NO_PLACEMENT,
                       status=f"{reason}: press New container (it goes first into the next crate)")
    if action == "take" and state.phase == PLANNED:
        return replace(state, order=o, status=f"take the {name} from shelf slot {slot + 1} and place it as shown, "
                                                 "then confirm")
    return replace(state, order=o)


@folds(ev.SHELVED)
def _shelved(state: SessionState, rec: dict) -> SessionState:
    slot = _slot(rec, state)
    if state.phase != SHELVE or not state.attempt_open:
        raise Damaged(f"{_where(rec)} with no item to put on the shelf")
    item = Item(_number(rec, "w_m"), _number(rec, "h_m"), _number(rec, "d_m"), name=_text(rec, "name"))
    state = _last_attempt(state, outcome="shelved", shelf_slot=slot)
    o = state.order.stepped(("shelved", item, slot))
    o = replace(o, moves=(*o.moves, Move("shelved", state.step, item, slot, len(o.ops) - 1, state.attempts[-1])),
                shelf_attempts=_at(o.shelf_attempts, slot, state.attempts[-1]), decision="")
    return _after_command(replace(state, order=o), f"{item.name or 'item'} on shelf slot {slot + 1}", need_item=True)


@folds(ev.UNSHELVE)
def _unshelve(state: SessionState, rec: dict) -> SessionState:
    o = state.order
    if not o.moves or o.moves[-1].kind != "shelved":
        raise Damaged(f"{_where(rec)} when the last move in the crate was no shelving")
    m = o.moves[-1]
    o = o.without_op(m.op)
    o = replace(o, moves=o.moves[:-1], shelf_attempts=_at(o.shelf_attempts, m.slot, None), decision="")
    attempts = tuple(replace(a, outcome="undone") if a is m.attempt else a for a in state.attempts)
    then = "(it comes again)"
    if rec.get("short"):  # its given order has ended: it does not come again
        o, then = o.stepped(("ended_short", (m.item,))), SHORT_AFTER_UNDO
    return _after_command(replace(state, order=o, attempts=attempts),
                          f"took the {m.item.name or 'item'} off shelf slot {m.slot + 1} {then}")


@folds(ev.TAKE_FROM_SHELF)
def _take_from_shelf(state: SessionState, rec: dict) -> SessionState:
    """The station proposes the item of a slot next: it is the held item, measured when it arrived."""
    slot = _slot(rec, state)
    o = state.order
    shelved = o.shelf_attempts[slot]
    if o.progress.shelf[slot] is None or shelved is None:
        raise Damaged(f"{_where(rec)} slot {slot} is empty")
    item = o.progress.shelf[slot]
    step = state.step + 1  # a new step, as for an item presented
    attempt = replace(shelved, step=step, container=state.container, plan=None, plan_seq=None, outcome="",
                      placed_t=None, occupancy_after=None, check=None, check_seq=None, accepted=False,
                      shelf_slot=slot)
    return replace(_cycle_step(state), item_name=item.name, need_item=False, measurement=shelved.measurement,
                   attempts=(*state.attempts, attempt), attempt_open=True, placement=None, observed=None, step=step,
                   order=replace(o, taking=slot, decision=""))


@folds(ev.TAKE_CANCELLED)
def _take_cancelled(state: SessionState, rec: dict) -> SessionState:
    o = state.order
    if o.taking is None:
        raise Damaged(f"{_where(rec)} with no take proposed")
    state = _last_attempt(state, outcome="left on the shelf")
    item = o.progress.shelf[o.taking]
    return replace(state, order=replace(o, taking=None, decision=""), attempt_open=False, need_item=True,
                   placement=None, phase=AWAIT_ITEM, settled=False, status="",
                   done=f"left the {item.name if item is not None and item.name else 'item'} on shelf slot "
                        f"{o.taking + 1}")


@folds(ev.ORDER_ENDING)
def _order_ending(state: SessionState, rec: dict) -> SessionState:
    """No more goods of this order come. ``short`` (a known order's goods that never came, the held item's
    among them): they are not packed. Without it (an order not known, or a journal before it) a held item
    is taken to be the next order's and waits for it."""
    o = state.order
    if o.taking is not None:
        raise Damaged(f"{_where(rec)} while a take is proposed")
    held = not state.need_item
    if rec.get("short") is not None:
        short = parse_order_goods(rec["short"], rec)
        o = o.stepped(("ended_short", short))  # a ValueError (an order not known) is a damage note
        state = _last_attempt(state, outcome="short") if held else state
        done = f"order {o.number}: no more goods" + (f" ({short_text(len(short))})" if short else "")
    else:
        state = _last_attempt(state, outcome="returned") if held else state
        done = f"order {o.number}: no more goods" + (
            f" ({state.item_name or 'the held item'} waits for the next order)" if held else "")
    return _after_command(replace(state, order=replace(o, ending=True, decision="")), done, need_item=True,
                          attempt_open=False)


def short_text(n: int) -> str:
    """"3 goods short, not packed"."""
    return f"{n} good{'s' * (n != 1)} short, not packed"


@folds(ev.ORDER_COMPLETE)
def _order_complete(state: SessionState, rec: dict) -> SessionState:
    """The order's last crate closed (its shelf is empty); the next order starts, not known until told."""
    o = state.order
    if o.taking is not None:
        raise Damaged(f"{_where(rec)} while a take is proposed")
    progress = o.progress.closed()
    closed, container = state.closed, state.container
    if state.placed:
        occupancy, items = rec.get("occupancy"), rec.get("items")
        closed = (*closed, ClosedContainer(state.container, None if occupancy is None else float(occupancy),
                                           None if items is None else int(items), state.placed, o.number))
        container += 1
    crates = progress.crates_used
    order = OrderState.start(o.number + 1, o.slots, container, done=(*o.done, progress))
    short = f", {short_text(len(progress.short))}" if progress.short else ""
    if progress.skipped:  # set aside by the operator: the order goes out without them too
        short += f", {progress.skipped} skipped, not packed"
    return _after_command(state, f"order {o.number} complete: {progress.items_placed} item"
                                 f"{'s' * (progress.items_placed != 1)} in {crates} crate{'s' * (crates != 1)}"
                                 f"{short}",
                          container=container, placed=(), closed=closed, order=order)


# --- what the cycle's commands also do to the order ------------------------------------------------


@also_folds(ev.SESSION_START)
def _shelf_slots(before: SessionState, after: SessionState, rec: dict) -> SessionState:
    """``session_start``'s ``shelf_slots``: the shelf the session has (absent in journals before the shelf:
    the configuration's, none by default), so a journal folds alone."""
    if rec.get("shelf_slots") is None:
        return after
    slots = _integer(rec, "shelf_slots")
    if slots < 0:
        raise Damaged(f"{_where(rec)} shelf_slots must be 0 or more, got {slots}")
    o = after.order
    return replace(after, order=OrderState.start(o.number, slots, o.first_container, done=o.done))


@also_folds(ev.CONFIRM)
def _confirmed(before: SessionState, after: SessionState, rec: dict) -> SessionState:
    o = before.order
    if o.taking is not None:
        slot = o.taking
        item, attempt = o.progress.shelf[slot], o.shelf_attempts[slot]
        o = o.stepped(("taken", slot))
        move = Move("taken", before.step, item, slot, len(o.ops) - 1, attempt)
        o = replace(o, shelf_attempts=_at(o.shelf_attempts, slot, None), taking=None)
    else:
        item = _held_good(before)
        o = o.stepped(("placed", item))
        move = Move("placed", before.step, item, None, len(o.ops) - 1)
    return replace(after, order=replace(o, moves=(*o.moves, move), decision=""))


@also_folds(ev.SKIP)
def _skipped(before: SessionState, after: SessionState, rec: dict) -> SessionState:
    o = before.order
    if o.taking is not None:
        raise Damaged(f"{_where(rec)} while a take is proposed (take_cancelled comes first)")
    item = _held_good(before) if before.attempt_open and not before.need_item else None
    if item is not None:
        o = o.stepped(("skipped_item", item))
    return replace(after, order=replace(o, decision=""))


@also_folds(ev.UNDO)
def _undone(before: SessionState, after: SessionState, rec: dict) -> SessionState:
    o = before.order
    if o.taking is not None:
        raise Damaged(f"{_where(rec)} while a take is proposed (take_cancelled comes first)")
    if not o.moves:  # a journal whose placements the order did not see (none here): nothing to take back
        return after
    m = o.moves[-1]
    if m.kind == "shelved":
        raise Damaged(f"{_where(rec)} when the last move was a shelving (unshelve undoes it)")
    o = o.without_op(m.op)
    attempts = o.shelf_attempts if m.slot is None else _at(o.shelf_attempts, m.slot, m.attempt)
    if rec.get("short"):  # taken out of the crate after its given order ended: short, not to come
        o = o.stepped(("ended_short", (m.item,)))
        after = replace(after, done=f"{after.done} {SHORT_AFTER_UNDO}")
    return replace(after, order=replace(o, moves=o.moves[:-1], shelf_attempts=attempts, decision=""))


@also_folds(ev.NEW_CONTAINER)
def _crate_closed(before: SessionState, after: SessionState, rec: dict) -> SessionState:
    o = before.order
    if o.taking is not None:
        raise Damaged(f"{_where(rec)} while a take is proposed (take_cancelled comes first)")
    if before.placed:
        o = o.stepped(("crate_closed",))
    closed = after.closed
    if closed:
        closed = (*closed[:-1], replace(closed[-1], order=o.number))
    return replace(after, closed=closed, order=replace(o, moves=(), decision=""))
