"""The Station packing orders with a staging shelf, on the simulated station: shelf moves, Undo of
them, "Order complete", the journal folding to what the Station held, and replay of such a session."""

from __future__ import annotations

import dataclasses
import json
import random
from collections import Counter

import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from smartpack.domain import Item
from smartpack.journal import schema as ev
from smartpack.journal.fold import fold, fold_event
from smartpack.journal.order_folds import short_text
from smartpack.orders import Order, ShelfConfig
from smartpack.recording import SessionRecorder, read_journal
from smartpack.replay import replay_session
from smartpack.review_states import load_session
from smartpack.session import MISPLACED, NO_PLACEMENT, PLANNED, SHELVE, Station
from smartpack.sources.sim import SimSource, catalog_items
from smartpack.station import StationConfig
from smartpack.summary import session_summary, summary_csv


class CrateLog(SimSource):
    """The simulated station, keeping the names of the items in every crate it closed."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.crates: list[list[str]] = []

    def new_container(self) -> None:
        self.crates.append([c.name for c in self._placed])
        super().new_container()


def shelf_config(slots: int = 2, keep: int = 0) -> StationConfig:
    cfg = StationConfig()
    return dataclasses.replace(cfg, shelf=ShelfConfig(slots=slots, keep=keep),
                               planning=dataclasses.replace(cfg.planning, rollouts=0))


def an_order(cfg: StationConfig, n: int, seed: int, name: str = "A") -> Order:
    rng = random.Random(seed)
    return Order(name, tuple(Item(c.w_m, c.h_m, c.d_m, name=c.name) for c in rng.choices(catalog_items(cfg), k=n)))


def step(station: Station):
    """The operator does what the station says (a shelf move, a placement, a new crate)."""
    s = station.state()
    if s.phase == PLANNED:
        return station.confirm(s.step)
    if s.phase == SHELVE:
        return station.shelve()
    if s.phase == NO_PLACEMENT:
        return station.new_container()
    if s.phase == MISPLACED:
        return station.accept_placement(s.step)
    return station.skip()


def check_against_the_simulator(station: Station, source: CrateLog) -> None:
    """What the journal's fold holds is what the simulated operator did: the shelf, the open crate, the
    closed crates."""
    s = station.journal.state
    o = s.order
    on_shelf = {k: it.name for k, it in enumerate(o.progress.shelf) if it is not None and k != o.taking}
    assert on_shelf == {k: c.name for k, c in source.shelf.items()}
    assert [p.name for p in s.placed] == [c.name for c in source._placed]
    assert [[p.name for p in c.placed] for c in s.closed] == source.crates


def test_a_shelf_move_its_take_undo_and_order_complete(tmp_path):
    cfg = shelf_config(2)
    source = CrateLog(cfg, rng=3)
    recorder = SessionRecorder(tmp_path, "shelf", cfg)
    order = an_order(cfg, 30, seed=1)
    station = Station(cfg, source, recorder, orders=(order,))
    s = station.start()
    assert s.order.known and s.order.progress.known == order.items
    seen = Counter()
    undone_shelving = undone_take = False
    for _ in range(80):
        before = station.state()
        s = step(station)
        check_against_the_simulator(station, source)
        seen[before.phase] += 1
        if before.phase == SHELVE and not undone_shelving:  # Undo takes the item off the shelf again
            slot = before.order.decision_slot
            assert s.order.progress.shelf[slot] is not None and f"on shelf slot {slot + 1}" in s.message
            s = station.undo()
            assert s.order.progress.shelf[slot] is None and "off shelf slot" in s.message
            assert source.queued[0] == before.item_name  # it comes again, after the held item
            check_against_the_simulator(station, source)
            undone_shelving = True
        if before.phase == PLANNED and before.order.taking is not None and not undone_take:
            slot = before.order.taking
            assert "from shelf slot" in before.message and s.order.progress.shelf[slot] is None
            s = station.undo()  # the taken item goes back onto its slot
            assert s.order.progress.shelf[slot] is not None
            check_against_the_simulator(station, source)
            undone_take = True
        if s.order.number > 1:
            break
    assert undone_shelving and undone_take, seen
    done = s.order.done[0]
    assert s.order.number == 2 and not done.on_shelf() and done.items_placed + done.skipped == len(order.items)
    # The next order is not known: the operator ends it; its shelf is emptied first.
    for _ in range(40):
        if station.state().order.progress.on_shelf():
            break
        step(station)
    assert station.state().order.progress.on_shelf(), "no shelving in the second order"
    s = station.order_complete()
    assert "no more goods" in s.message
    for _ in range(20):
        if station.state().order.number == 3:
            break
        assert station.state().phase in (PLANNED, NO_PLACEMENT)  # the shelf's items, proposed in turn
        step(station)
    s = station.state()
    assert s.order.number == 3 and not s.order.done[1].on_shelf() and s.placed == ()
    check_against_the_simulator(station, source)
    station.close()
    records, _ = read_journal(recorder.path / "journal.jsonl")
    events = Counter(r["event"] for r in records)
    assert events[ev.SHELVED] and events[ev.TAKE_FROM_SHELF] and events[ev.UNSHELVE] and events[ev.ORDER_COMPLETE] == 2
    assert repr(fold(records, cfg).order) == repr(station.journal.state.order)
    report = replay_session(recorder.path)
    assert report.complete and report.plans > 0
    assert report.differences == [], [str(d) for d in report.differences]
    # Review and export show the orders, their crates and the shelf moves.
    review = load_session(recorder.path)
    assert any(st.phase == SHELVE and "on shelf slot" in st.message for st in review.states)
    assert {st.order.number for st in review.states} >= {1, 2}
    summary = session_summary(recorder.path)
    assert [o["order"] for o in summary["orders"]] == [1, 2, 3]
    first = summary["orders"][0]
    assert first["known"] and first["complete"] and first["shelf_moves"] > 0 and first["name"] == "A"
    assert first["items_placed"] + first["skipped"] == len(order.items) and first["on_shelf"] == 0
    assert any(it["outcome"] == "shelved" and it["shelf_slot"] for it in summary["items"])
    assert any(it["outcome"] == "placed" and it["shelf_slot"] for it in summary["items"])
    assert {c["order"] for c in summary["containers"]} == {1, 2, 3}
    assert ",occupancy_after,order,shelf_slot," in summary_csv(summary).splitlines()[0]


def end_order_a_early(tmp_path, first: Order, rng: int, until, undo: bool = False
                      ) -> tuple[Station, SessionRecorder, list[str]]:
    """A station given orders ``first`` and B; the operator does as told until ``until(state)`` holds with an
    item of ``first`` held, presses Order complete (then Undo, with ``undo``: the last item placed comes out
    of the crate), then packs what is proposed until B starts. Returns the station (closed), its recorder
    and the names of ``first``'s goods that were short."""
    cfg = shelf_config(2)
    source = CrateLog(cfg, rng=rng)
    recorder = SessionRecorder(tmp_path, "short", cfg)
    second = an_order(cfg, 4, seed=12, name="B")
    station = Station(cfg, source, recorder, orders=(first, second))
    s = station.start()
    while not (until(s) and s.phase in (PLANNED, SHELVE) and s.order.taking is None):
        assert s.order.number == 1, "order A ended before the moment came"
        s = step(station)
        check_against_the_simulator(station, source)
    assert s.item_name != second.items[0].name
    held = s.item_name
    short = [g.name for g in s.order.to_come()]
    assert held in short and len(short) == len(first.items) - s.order.progress.items_arrived
    assert sorted(short) == sorted([*source.queued, held])  # the simulator's goods to come, and the held one
    s = station.order_complete(s.version)
    check_against_the_simulator(station, source)
    listed = list(short)  # what order_ending says
    if undo:  # the last move undone (a shelving, or a placement): the item cannot come again, its order ended
        last = station.journal.state.order.moves[-1]
        assert last.kind in ("shelved", "placed")
        short.append(last.item.name)
        s = station.undo(s.version)  # journalled short (checked below); the fold's message: test_order_fold
        check_against_the_simulator(station, source)
    for _ in range(10):  # the shelf's items are packed first, then order B starts with its own first good
        if s.order.number == 2:
            break
        assert s.order.taking is not None or s.phase == NO_PLACEMENT, s.phase
        s = step(station)
        check_against_the_simulator(station, source)
    assert s.order.number == 2 and s.item_name == second.items[0].name and source.held.kind == s.item_name
    assert short_text(len(short)) in s.message and short_text(len(short)).startswith(f"{len(short)} good")
    assert source.queued == tuple(g.name for g in second.items[1:])
    done = s.order.done[0]
    assert [g.name for g in done.short] == short and not done.on_shelf()
    closed = station.journal.state.closed
    packed = [p.name for c in closed if c.order == 1 for p in c.placed]
    assert packed == [n for crate in source.crates for n in crate]  # what the simulated operator packed
    skipped = [a.name for a in station.journal.state.attempts if a.outcome == "skipped"]
    assert Counter(packed) + Counter(skipped) + Counter(short) == Counter(g.name for g in first.items)  # none lost
    assert len(packed) == done.items_placed  # nor packed twice
    station.close()
    records, _ = read_journal(recorder.path / "journal.jsonl")
    ending = [r for r in records if r["event"] == ev.ORDER_ENDING]
    assert len(ending) == 1 and [g[3] for g in ending[0]["short"]] == listed and ending[0]["returned"] is None
    undone_short = [r["name"] for r in records if r["event"] in (ev.UNDO, ev.UNSHELVE) and r.get("short")]
    assert undone_short == short[len(listed):]
    assert repr(fold(records, cfg).order) == repr(station.journal.state.order)
    report = replay_session(recorder.path)
    assert report.complete and report.differences == [], [str(d) for d in report.differences]
    summary = session_summary(recorder.path)
    assert summary["orders"][0]["short"] == short and summary["orders"][0]["items_placed"] == len(packed)
    assert [it["outcome"] for it in summary["items"] if it["name"] == held][-1] == "short"
    assert len(station.state().history) == len(packed) + sum(it["order"] == 2 and it["outcome"] == "placed"
                                                            for it in summary["items"])  # short goods: no step
    review = load_session(recorder.path)  # the review says so too, and counts them out of the packed
    said = [st for st in review.states if short_text(len(short)) in st.message]
    assert said and said[-1].order.done[0].items_placed == len(packed)  # the last: "order 1 complete: ..."
    return station, recorder, short


def test_goods_kept_to_choose_from_are_shelved_taken_undone_and_replayed(tmp_path):
    cfg = shelf_config(3, keep=2)
    source = CrateLog(cfg, rng=5)
    recorder = SessionRecorder(tmp_path, "keep", cfg)
    order = an_order(cfg, 16, seed=2)
    station = Station(cfg, source, recorder, orders=(order,))
    station.start()
    kept = undone = False
    held_with_kept = 0  # the most goods on the shelf while the held item is proposed a place in the crate
    for _ in range(80):
        before = station.state()
        if before.phase == PLANNED and before.order.taking is None:
            held_with_kept = max(held_with_kept, len(before.order.progress.on_shelf()))
        if before.phase == SHELVE:
            kept = kept or "to choose from" in before.message
            assert "then Confirm on shelf (" in before.message  # the operator is told why it waits
        s = step(station)
        check_against_the_simulator(station, source)
        if before.phase == SHELVE and not undone:
            s = station.undo()  # off the shelf again, and it comes again
            check_against_the_simulator(station, source)
            undone = True
        if s.order.number > 1:
            break
    assert kept and undone and held_with_kept == 2  # two wait on the shelf while others go in
    done = station.state().order.done[0]
    assert not done.on_shelf() and done.items_placed == len(order.items)
    assert done.shelf_moves >= 4  # at least two goods kept, each shelved and taken
    station.close()
    records, _ = read_journal(recorder.path / "journal.jsonl")
    assert repr(fold(records, cfg).order) == repr(station.journal.state.order)
    report = replay_session(recorder.path)
    assert report.complete and report.plans > 0
    assert report.differences == [], [str(d) for d in report.differences]


def test_order_complete_pressed_early_on_a_known_order_leaves_its_rest_short(tmp_path):
    first = an_order(shelf_config(2), 6, seed=11)
    _, _, short = end_order_a_early(tmp_path, first, 5, lambda s: s.order.progress.items_arrived == 2)
    assert short == [g.name for g in first.items[2:]]  # the third good was held


def test_order_complete_pressed_with_items_on_the_shelf_packs_them_first(tmp_path):
    station, _, short = end_order_a_early(tmp_path, an_order(shelf_config(2), 30, seed=1), 3,
                                          lambda s: bool(s.order.progress.on_shelf()))
    assert short and station.state().order.done[0].shelf_moves >= 2  # on the shelf, and taken off it


def test_an_item_undone_after_a_given_order_ended_is_short_too(tmp_path):
    end_order_a_early(tmp_path, an_order(shelf_config(2), 30, seed=1), 3, lambda s: bool(s.order.progress.on_shelf()),
                      undo=True)


def test_with_no_shelf_an_order_is_packed_crate_after_crate():
    cfg = shelf_config(0)
    source = CrateLog(cfg, rng=4)
    order = an_order(cfg, 40, seed=2)
    station = Station(cfg, source, orders=(order,))
    station.start()
    for _ in range(120):
        s = step(station)
        check_against_the_simulator(station, source)
        if s.order.number > 1:
            break
    done = s.order.done[0]
    assert done.crates_used >= 2 and done.items_placed + done.skipped == len(order.items)
    assert sum(done.crate_items) == done.items_placed


COMMANDS = ("confirm", "shelve", "undo", "skip", "new_container", "order_complete", "retry")


@pytest.mark.slow
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          phases=(Phase.explicit, Phase.generate))  # shrinking re-runs whole rendered sessions: minutes
@given(commands=st.lists(st.sampled_from(COMMANDS), min_size=4, max_size=14), slots=st.integers(0, 3),
       seed=st.integers(0, 2**16), known=st.booleans(), kept=st.booleans())
@example(commands=["new_container", "order_complete", "new_container", "undo", "confirm", "undo", "confirm", "skip",
                   "shelve"], slots=0, seed=191, known=False, kept=False)  # an undone item stayed in the simulator's
# crate
def test_no_good_is_lost_or_packed_twice_and_the_journal_folds_to_the_station(commands, slots, seed, known, kept):
    cfg = shelf_config(slots, keep=slots - 1 if kept and slots > 1 else 0)
    source = CrateLog(cfg, rng=seed)
    order = an_order(cfg, 6, seed) if known else None
    station = Station(cfg, source, orders=(order,) if known else ())
    folded = [station.journal.state]

    def refold(rec, state):  # the record as the journal holds it (JSON), folded, against the Station's state
        folded.append(fold_event(folded[-1], json.loads(json.dumps(rec))))
        assert repr(folded[-1]) == repr(state)

    station.journal.observers.append(refold)
    station.start()
    for command in commands:
        s = station.state()
        if command == "confirm":
            station.confirm(s.step)
        elif command == "retry":
            station.retry()
        else:  # shelve, undo, skip, new_container, order_complete: pressed on the state shown
            getattr(station, command)(s.version)
        check_against_the_simulator(station, source)
        s = station.journal.state
        for done in s.order.done:
            assert not done.on_shelf()  # the shelf is empty when an order closes
        if known and s.order.number == 1:  # every good of the order is packed, on the shelf, skipped or to come
            held = source._held_item is not None and s.order.taking is None
            p = s.order.progress
            assert (p.items_placed + len(p.on_shelf()) + p.skipped + len(p.short) + len(source.queued) + held
                    == len(order.items))
