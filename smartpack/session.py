"""The Station: the packing cycle as a state machine, shared by the dashboard and the CLI.

await item -> measure -> plan -> await placement -> confirm -> re-capture -> record step -> ...

Every operator command is a method that returns a ``StationState`` snapshot. Commands are
serialised by one lock, and ``confirm`` carries the step it confirms, so two clients pressing at
the same moment confirm the step once. The library knows nothing of the UI: the dashboard draws
snapshots and calls these methods from worker threads.

The Station is a small facade over three pieces: the journal (``JournalWriter``: every command
becomes an event, written and folded by ``smartpack.journal.fold``, whose result is the session's
state), the cycle's steps (``PackingCycle``: cameras, measurement, planning) and the simulator's
hooks (``SimulatedStation``).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace
from typing import Any

from smartpack.auto_confirm import StillWatch
from smartpack.cycle import PackingCycle, SimulatedStation, shelf_hooks, station_hooks
from smartpack.domain import Item, PlacedItem, Placement
from smartpack.geometry import DepthFrame
from smartpack.heightmap import HeightMap, build_heightmap
from smartpack.journal import schema as ev
from smartpack.journal.fold import (  # noqa: F401  (the phases and StepRecord are the Station's API too)
    AWAIT_ITEM,
    CAMERA_LOST,
    MISPLACED,
    NO_PLACEMENT,
    PLANNED,
    PLAYBACK_ENDED,
    SessionState,
    StepRecord,
)
from smartpack.journal.order_folds import SHELVE  # noqa: F401  (a phase of the Station's API too)
from smartpack.journal.order_state import OrderState
from smartpack.journal.writer import JournalWriter
from smartpack.measure import ObjectMeasurement
from smartpack.orders import Order
from smartpack.placement_check import PlacementObservation, imager_positions
from smartpack.planning import get_planner
from smartpack.planning.knowledge import session_knowledge
from smartpack.sources.base import FrameSource, SourceError
from smartpack.station import StationConfig


@dataclass(frozen=True)
class StationState:
    """A snapshot of the station for drawing; every field is immutable."""

    version: int
    """Increments on every change."""
    step: int
    """The step being worked on: each item presented is a new step, from 1 (``SessionState.step``)."""
    container: int
    """1-based count of containers in this session."""
    phase: str
    message: str
    """The last error or status, for the operator."""
    item_name: str = ""
    picker_frame: DepthFrame | None = None
    container_frame: DepthFrame | None = None
    measurement: ObjectMeasurement | None = None
    heightmap: HeightMap | None = None
    placement: Placement | None = None
    placed: tuple[PlacedItem, ...] = ()
    history: tuple[StepRecord, ...] = ()
    occupancy: float = 0.0
    """Placed item volume (as measured) / container L x W x H_max."""
    session_path: str = ""
    observed: PlacementObservation | None = None
    """The placement check of the item just confirmed while it waits for Accept or Re-check (``MISPLACED``)."""
    order: OrderState = OrderState()
    """The open order: its number, progress and shelf (``smartpack.journal.order_state``)."""


def configured_orders(config: StationConfig) -> tuple[Order, ...]:
    """The order ``planning.order_m`` gives the station (none when empty); sizes as held, ``w`` the longer side."""
    items = tuple(Item(max(w, h), min(w, h), d) for w, h, d in config.planning.order_m)
    return (Order("1", items),) if items else ()


class Station:
    """The packing station (module docstring).

    Args:
        config: the station configuration in force.
        source: the two cameras (simulated, recorded or live).
        recorder: the session recorder (``smartpack.recording.SessionRecorder``), or None to record nothing.
        planner: a planner name; default ``config.planning.planner``.
        rng: the planner's seed.
        hooks: what the simulator does when the operator acts; default the source's own when it is a
            simulated station (``smartpack.cycle.station_hooks``).
        orders: the orders the warehouse gives, packed in turn (default: ``planning.order_m``'s, if any);
            after them each order is not known and ends with the operator's "Order complete".
    """

    def __init__(self, config: StationConfig, source: FrameSource, recorder: Any = None, planner: str | None = None,
                 rng: int | None = 0, hooks: SimulatedStation | None = None, orders: tuple[Order, ...] | None = None):
        self.source = source
        self.recorder = recorder
        self.planner_name = planner or config.planning.planner
        # The assortment the planner looks ahead with, fixed for the session (session_start records it,
        # and replay plans with it): the source's when it knows it (the simulator's catalog, a
        # recorded session's), else the configured one (planning.goods_m).
        self.goods: tuple[Item, ...] = tuple(source.goods) or config.planning.goods()
        # What smart is told (session_knowledge, which replay calls too): the configured order or goods_m with
        # its frequencies when the goods are the configured ones, else the source's goods as an assortment.
        self.knowledge = session_knowledge(self.goods, config.planning)
        self.journal = JournalWriter(config, recorder)
        self.hooks = hooks if hooks is not None else station_hooks(source)
        self._cycle = PackingCycle(self.journal, source, self.hooks, get_planner(self.planner_name),
                                   self.planner_name, rng, self.knowledge,
                                   configured_orders(config) if orders is None else orders, shelf_hooks(source))
        self._lock = threading.RLock()
        self._version = 0
        self._listeners: list = []
        self._watch: tuple[int, StillWatch] | None = None  # auto-confirm: (the version it watches, the watch)

    @property
    def config(self) -> StationConfig:
        """The configuration in force (the last ``reconfigure``'s)."""
        return self.journal.state.config

    # -- observers ------------------------------------------------------------------------------
    def subscribe(self, callback) -> None:
        """Call ``callback(state)`` after every change (from the thread that made it)."""
        self._listeners.append(callback)

    def state(self) -> StationState:
        with self._lock:
            s, v = self.journal.state, self._cycle.views
            return StationState(
                version=self._version, step=s.step, container=s.container, phase=s.phase, message=s.message,
                item_name=s.item_name, picker_frame=v.picker_frame, container_frame=v.container_frame,
                measurement=v.measurement, heightmap=v.heightmap, placement=s.placement, placed=s.placed,
                history=s.history, occupancy=s.occupancy, session_path=str(getattr(self.recorder, "path", "")),
                observed=s.observed,
                order=s.order,
            )

    def _changed(self) -> StationState:
        self._version += 1
        snapshot = self.state()
        for callback in list(self._listeners):
            callback(snapshot)
        return snapshot

    def _write(self, event: str, **fields) -> SessionState:
        return self.journal.write(event, **fields)

    def close(self) -> None:
        """End the session: close the recording (the source belongs to the caller)."""
        with self._lock:
            self.journal.close()

    # -- the cycle ------------------------------------------------------------------------------
    def start(self) -> StationState:
        """Capture the container, present the first item, measure and plan."""
        with self._lock:
            self._write(ev.SESSION_START, source=self.source.name, planner=self.planner_name,
                        goods=[[g.w_m, g.h_m, g.d_m] for g in self.goods], shelf_slots=self.config.shelf.slots)
            self._cycle.start_order()
            if self._cycle.capture_container():
                self._cycle.next_item()
            return self._changed()

    def _ended(self) -> bool:
        """The playback ended: every command needs a frame the recording does not have, so none
        changes anything (no undo that could never be followed by a capture)."""
        return self.journal.state.phase == PLAYBACK_ENDED

    def _held_back(self) -> bool:
        """A misplaced item awaits Accept or Re-check: Skip, New container and Retry, which act on the held
        item, change nothing (there is none yet: the next one waits); Undo takes the misplaced one out."""
        return self.journal.state.phase == MISPLACED

    def reconfigure(self, config: StationConfig) -> StationState:
        """Adopt a new configuration (e.g. a calibrated container camera), then capture and plan again."""
        with self._lock:
            self._write(ev.RECONFIGURE, station_toml=config.to_toml())
            return self._container_changed()

    def retry(self) -> StationState:
        """Measure the held item again (and re-capture the container if the camera was lost)."""
        with self._lock:
            if self._ended() or self._held_back():
                return self.state()
            lost = self.journal.state.phase == CAMERA_LOST
            self._write(ev.RETRY, step=self.journal.state.step, phase=self.journal.state.phase)
            if not lost and self.journal.state.order.taking is not None:
                self._cycle.carry_on()  # the take is decided again (the shelf item is not on the picker)
            elif not lost:
                self._cycle.measure_and_plan()
            elif self._cycle.capture_container():
                self._cycle.carry_on()
            return self._changed()

    def poll(self) -> StationState | None:
        """While waiting for an item, look again; returns the new state if anything changed."""
        with self._lock:
            s = self.journal.state
            if s.phase != AWAIT_ITEM:
                return None
            before = s.measurement.code if s.measurement is not None else None  # a failure is falsy
            try:
                looked = self._cycle.look()
            except SourceError as exc:
                self._write(ev.POLL, step=s.step)
                self._cycle.picker_failed(exc)
                return self._changed()
            # A look is journalled only when its outcome changes: waiting must not flood the journal.
            if not looked[1] and looked[1].code == before:
                return None
            self._write(ev.POLL, step=s.step)
            self._cycle.measure_and_plan(looked)
            return self._changed()

    def confirm(self, step: int, auto: bool = False) -> StationState:
        """The operator placed the item of ``step``; a stale or repeated confirmation changes nothing.
        ``auto``: the station confirmed by itself (``watch_placement``), journalled so."""
        with self._lock:
            s = self.journal.state
            if step != s.step or s.phase != PLANNED or not s.placement:
                self._write(ev.CONFIRM_REFUSED, step=step, current_step=s.step, phase=s.phase)
                # Said to the caller only: on the screens the operator's instruction stays (a double-click).
                return replace(self.state(), message=f"step {step} is not awaiting confirmation "
                                                     f"(current step {s.step}, {s.phase})")
            planned, planned_on = s.placement, self._cycle.views.heightmap
            self.hooks.place(planned)
            extra = {"auto": True} if auto else {}
            self._write(ev.CONFIRM, step=s.step, container=s.container, name=s.item_name, **extra)
            if self._cycle.capture_container() and self._cycle.check_placement(planned, planned_on):
                self._cycle.carry_on()
            return self._changed()

    def watch_placement(self, frame: DepthFrame, t_s: float) -> StationState | None:
        """Auto-confirm (station.toml ``placement_check.auto_confirm``): a streamed container ``frame``, seen
        at ``t_s`` (monotonic seconds), while a proposal waits; confirms, and returns the new state, once the
        item has been seen in place with nothing else over the container for ``still_s``. None otherwise."""
        with self._lock:
            s, check = self.journal.state, self.config.placement_check
            planned_on = self._cycle.views.heightmap
            if not check.auto_confirm or s.phase != PLANNED or not s.placement or planned_on is None:
                self._watch = None
                return None
            if self._watch is None or self._watch[0] != self._version:
                cc = self.config.container_camera
                self._watch = (self._version, StillWatch(s.placement, planned_on, check,
                                                         imager_positions(cc.T, cc.baseline_m)))
            try:
                hm = build_heightmap(frame, self.config)
            except ValueError:  # a frame with no valid pixel: nothing seen
                return None
            if hm.shape != planned_on.shape or not self._watch[1].sample(t_s, hm):
                return None
            self._watch = None
            return self.confirm(s.step, auto=True)

    def _misplaced(self, step: int, refused: str) -> bool:
        """``step``'s item is the misplaced one awaiting Accept or Re-check; else the press is journalled
        as ``refused`` (a stale or repeated press) and changes nothing."""
        s = self.journal.state
        if step == s.step and s.phase == MISPLACED:
            return True
        self._write(refused, step=step, current_step=s.step, phase=s.phase)
        return False

    def accept_placement(self, step: int) -> StationState:
        """The operator leaves the misplaced item of ``step`` where the check saw it: that pose is journalled as
        its placement, and the next item comes (its plan is made on the container as captured)."""
        with self._lock:
            if not self._misplaced(step, ev.CHECK_REFUSED[0]):
                return self.state()
            self._write(ev.PLACEMENT_ACCEPTED, step=step, name=self.journal.state.item_name)
            self._cycle.carry_on()
            return self._changed()

    def recheck_placement(self, step: int) -> StationState:
        """The operator fixed the misplaced item of ``step``: capture the container and check it again; the next
        item comes once it is where proposed."""
        with self._lock:
            if not self._misplaced(step, ev.CHECK_REFUSED[1]):
                return self.state()
            self._write(ev.PLACEMENT_RECHECK, step=step, name=self.journal.state.item_name)
            self.hooks.fix_last(self.journal.state.placement)
            if self._cycle.capture_container() and self._cycle.recheck_placement():
                self._cycle.carry_on()
            return self._changed()

    def _stale(self, command: str, seen_version: int | None) -> bool:
        """A command pressed on a state that has changed since (a double-click, a second browser):
        journalled and ignored."""
        if seen_version is None or seen_version == self._version:
            return False
        self._write(f"{command}_refused", seen_version=seen_version, version=self._version,
                    step=self.journal.state.step)
        return True

    def skip(self, seen_version: int | None = None) -> StationState:
        """Set the held item aside and present the next one. ``seen_version``: the ``StationState.version``
        the operator acted on; a press on an older state changes nothing (as for ``confirm``)."""
        with self._lock:
            if self._stale(ev.SKIP, seen_version) or self._ended() or self._held_back():
                return self.state()
            if self.journal.state.order.taking is not None:  # the shelf item stays on its slot for now
                self._cycle.cancel_take()
                self._cycle.next_item()
                return self._changed()
            s = self.journal.state
            self._write(ev.SKIP, step=s.step, name=s.item_name)
            self._cycle.next_good()
            return self._changed()

    def new_container(self, seen_version: int | None = None) -> StationState:
        """Close this container and start an empty one; the held item is planned again.

        ``seen_version``: as for ``skip``."""
        with self._lock:
            if self._stale(ev.NEW_CONTAINER, seen_version) or self._ended() or self._held_back():
                return self.state()
            self._cycle.cancel_take()
            s = self.journal.state
            self._write(ev.NEW_CONTAINER, closed=s.container, occupancy=s.occupancy, items=len(s.placed))
            self.hooks.new_container()
            return self._container_changed()

    def undo(self, seen_version: int | None = None) -> StationState:
        """Take the last confirmed item back out; the held item is planned again.

        ``seen_version``: as for ``skip``."""
        with self._lock:
            if self._stale(ev.UNDO, seen_version) or self._ended():
                return self.state()
            self._cycle.cancel_take()
            s = self.journal.state
            moves = s.order.moves
            # A given order that is ending has no goods to come: an item that would come again (off the shelf,
            # or out of the crate when it came straight from the picker) is short, as the rest of the order.
            comes_again = bool(moves) and moves[-1].kind in ("shelved", "placed")
            short = {"short": True} if s.order.known and s.order.ending and comes_again else {}
            if moves and moves[-1].kind == "shelved":  # the item comes off the shelf, to come again
                self._cycle.shelf.unshelve(moves[-1].slot)
                if short:
                    self._cycle.shelf.drop_rest()
                self._write(ev.UNSHELVE, step=moves[-1].step, slot=moves[-1].slot, name=moves[-1].item.name, **short)
                return self._container_changed()
            if not s.placed:
                self._write(ev.NOTHING_TO_UNDO, step=s.step, container=s.container)
                return self._changed()
            last = s.placed[-1]
            self.hooks.remove_last()
            if s.order.known or s.order.slots:  # back onto its slot, or among the order's goods to come
                self._cycle.shelf.unplace(moves[-1].slot if moves else None)
            if short:
                self._cycle.shelf.drop_rest()
            self._write(ev.UNDO, step=last.step, name=last.name, **short)
            return self._container_changed()

    def shelve(self, seen_version: int | None = None) -> StationState:
        """The operator put the held item on the shelf slot proposed ("Confirm on shelf").

        ``seen_version``: as for ``skip``; a press when no shelving is proposed changes nothing."""
        with self._lock:
            if self._stale("shelve", seen_version) or self._ended() or self._held_back():
                return self.state()
            s = self.journal.state
            if s.phase != SHELVE:
                self._write(ev.CONFIRM_REFUSED, step=s.step, current_step=s.step, phase=s.phase)
                return replace(self.state(), message=f"no shelving is proposed ({s.phase})")
            slot, m = s.order.decision_slot, s.measurement
            self._cycle.shelf.shelve(slot)
            self._write(ev.SHELVED, step=s.step, slot=slot, name=s.item_name, w_m=m.w_m, h_m=m.h_m, d_m=m.d_m)
            self._cycle.next_good()
            return self._changed()

    def order_complete(self, seen_version: int | None = None) -> StationState:
        """The operator says no more goods of this order come: the shelf's items are packed (the station
        proposes each), then the order's last crate closes and the next order starts in an empty crate.
        A known order's goods still to come, the held item among them, are short: journalled, never
        packed. An order not known: the held item waits for the next order. An item auto-confirm has seen
        in place is confirmed first (``watch_placement``). ``seen_version``: as for ``skip``."""
        with self._lock:
            if self._stale("order_complete", seen_version) or self._ended() or self._held_back():
                return self.state()
            s = self.journal.state
            if s.phase == PLANNED and self._watch is not None and self._watch[0] == self._version \
                    and self._watch[1].in_place:
                # Auto-confirm saw the item in place but not yet for still_s: the operator put it in and
                # pressed Order complete at once. It is packed (a Confirm, with its capture and check), not
                # short or returned. A check that finds it elsewhere leaves the order open: Accept or
                # Re-check first.
                self._watch = None
                self.confirm(s.step, auto=True)
                if self._ended() or self._held_back():
                    return self.state()
            self._cycle.cancel_take()
            s = self.journal.state
            fields = {"returned": None}
            if s.order.known:
                self._cycle.shelf.drop_rest()
                fields["short"] = ev.goods_list(s.order.to_come())
            elif not s.need_item:
                self._cycle.shelf.give_back()
                fields["returned"] = s.item_name
            self._write(ev.ORDER_ENDING, order=s.order.number, by="operator", **fields)
            self._cycle.next_good()
            return self._changed()

    def _container_changed(self) -> StationState:
        """Capture the container again and carry on with the item (the command's event says what was done)."""
        if self._cycle.capture_container():
            self._cycle.carry_on()
        return self._changed()


def placement_box_corners(p: Placement | PlacedItem) -> list[tuple[float, float]]:
    """(4,) footprint corners (x, y) in the container frame, metres."""
    w, h = p.w_m, p.h_m
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    return [(p.x_m + c * u - s * v, p.y_m + s * u + c * v) for u, v in ((-w / 2, -h / 2), (w / 2, -h / 2),
                                                                          (w / 2, h / 2), (-w / 2, h / 2))]
