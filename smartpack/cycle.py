"""The packing cycle's steps, as the ``Station`` runs them: capture the container, present the next
item, measure it, plan it.

Each step reads a camera, computes, and writes what came of it as a journal event
(``JournalWriter.write``), whose fold is the session's new state; what the cameras showed and what
was computed from it (frames, the height map, the measurement) is kept beside, in ``CameraViews``.
Called with the Station's lock held.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass, replace
from typing import Any, Protocol, runtime_checkable

from smartpack.domain import Item, Placement
from smartpack.geometry import DepthFrame
from smartpack.heightmap import HeightMap, build_heightmap
from smartpack.journal import schema as ev
from smartpack.journal.writer import JournalWriter
from smartpack.measure import ObjectMeasurement, measure_object
from smartpack.order_planning import plan_held, plan_take
from smartpack.placement_check import check_placement, imager_positions
from smartpack.planning.knowledge import Knowledge
from smartpack.recording import error_text
from smartpack.sources.base import EndOfRecording, FrameSource, SourceError
from smartpack.sources.checks import FrameChecks


@runtime_checkable
class SimulatedStation(Protocol):
    """A source that is a whole simulated station: its picker presents items, and its simulated
    operator does what the real one does at the container (``smartpack.sources.sim.SimSource``)."""

    def present_item(self) -> str:
        """The picker takes the next item; returns its name."""
        ...

    def place(self, placement: Placement) -> Any:
        """The operator puts the held item where ``placement`` says."""
        ...

    def remove_last(self) -> Any:
        """The operator takes the last placed item out again (undo)."""
        ...

    def fix_last(self, placement: Placement) -> Any:
        """The operator puts the last placed item where ``placement`` says (after the check saw it elsewhere)."""
        ...

    def new_container(self) -> None:
        """A fresh, empty container."""
        ...


class RealStation:
    """The hooks of a station with a person at it: the world changes by itself, and the picker names no item."""

    def present_item(self) -> str:
        return ""

    def place(self, placement: Placement) -> None:
        pass

    def remove_last(self) -> None:
        pass

    def fix_last(self, placement: Placement) -> None:
        pass

    def new_container(self) -> None:
        pass


@runtime_checkable
class ShelfHooks(Protocol):
    """A simulated station's picker and operator for orders and the staging shelf (slots from 0)."""

    def feed(self, goods) -> None:
        """The goods of an order (``Item``s with names) come next, in this order."""
        ...

    def shelve(self, slot: int) -> None:
        """The operator puts the held item on ``slot``."""
        ...

    def take(self, slot: int) -> None:
        """The operator takes the item of ``slot`` in hand, to place it."""
        ...

    def untake(self, slot: int) -> None:
        """The item taken from ``slot`` goes back onto it (the take was not done)."""
        ...

    def unshelve(self, slot: int) -> None:
        """Undo of a shelving: the item of ``slot`` goes back among the goods to come (it comes next)."""
        ...

    def unplace(self, slot: int | None) -> None:
        """After ``remove_last``: the item taken out goes back onto ``slot``, or among the goods to come (None)."""
        ...

    def give_back(self) -> None:
        """The held item goes back among the goods to come (it waits for the next order)."""
        ...

    def drop_rest(self) -> None:
        """A known order ended early: its goods still to come, and the held item, are short (never packed)."""
        ...


class NoShelf:
    """The shelf hooks of a station with a person at it: the operator moves the goods, nothing is simulated."""

    def feed(self, goods) -> None:
        pass

    def shelve(self, slot: int) -> None:
        pass

    def take(self, slot: int) -> None:
        pass

    def untake(self, slot: int) -> None:
        pass

    def unshelve(self, slot: int) -> None:
        pass

    def unplace(self, slot: int | None) -> None:
        pass

    def give_back(self) -> None:
        pass

    def drop_rest(self) -> None:
        pass


def shelf_hooks(source: FrameSource) -> ShelfHooks:
    """The simulator's shelf hooks when ``source`` simulates them, else a real station's (no-ops)."""
    return source if isinstance(source, ShelfHooks) else NoShelf()


def station_hooks(source: FrameSource) -> SimulatedStation:
    """The simulator's hooks when ``source`` is a simulated station, else a real station's (no-ops)."""
    return source if isinstance(source, SimulatedStation) else RealStation()


@dataclass
class CameraViews:
    """The last frames and what was computed from them (not journalled: the frames are in the recordings)."""

    picker_frame: DepthFrame | None = None
    container_frame: DepthFrame | None = None
    measurement: ObjectMeasurement | None = None
    """The last look at the held item (a look while waiting that changed nothing is not journalled)."""
    heightmap: HeightMap | None = None
    """None when the container changed since its last capture: no plan is made on a stale view."""


class PackingCycle:
    """The cycle's steps for one session (module docstring).

    Args:
        journal: writes each step's event and folds it.
        source: the two cameras.
        hooks: the simulated station's hooks (``station_hooks``).
        plan: the planner, ``(heightmap, item, planning, rng=, goods=) -> Placement``.
        planner_name: its name, journalled with each plan.
        rng_seed: the planner's seed, journalled with each plan.
        knowledge: what the planner is told of the goods to come where no order is known.
        orders: the orders given to the station, packed in turn (``start_order``).
        shelf: the simulated shelf's hooks (``shelf_hooks``).
    """

    def __init__(self, journal: JournalWriter, source: FrameSource, hooks: SimulatedStation, plan, planner_name: str,
                 rng_seed: int | None, knowledge: Knowledge, orders=(), shelf: ShelfHooks | None = None):
        self.journal = journal
        self.source = source
        self.hooks = hooks
        self.shelf = shelf if shelf is not None else NoShelf()
        self._orders = list(orders)
        self.views = CameraViews()
        self._plan = plan
        self._planner_name = planner_name
        self._rng_seed = rng_seed
        self._knowledge = knowledge
        self._frames = {"picker": 0, "container": 0}  # frames taken, when none is recorded
        self._checks = FrameChecks()  # a frame of another size, or a stale one, is a camera fault
        self._checking: tuple[Placement, HeightMap | None] | None = None  # the last confirmed plan, and its map

    @property
    def config(self):
        return self.journal.state.config

    def _record(self, camera: str, frame: DepthFrame) -> int:
        """The frame's index in its camera's recording (with no recorder: among the frames taken)."""
        recorder = self.journal.recorder
        if recorder is not None:
            try:
                return recorder.record_frame(camera, frame)
            except OSError as exc:  # a full disk, a read-only folder: raised on, after saying so
                # No plan on a view the session lacks: the camera counts as lost until a Retry records one.
                self.views.heightmap = None
                with contextlib.suppress(OSError):  # the journal may be on the full disk too
                    self.journal.write(ev.ERROR, camera=camera,
                                       message=f"its frame could not be recorded: {error_text(exc)}")
                raise
        self._frames[camera] += 1
        return self._frames[camera] - 1

    def capture_container(self) -> bool:
        """Capture the container and build its height map; False when the camera gave none."""
        try:
            frame = self._checks("container", self.source.container_frame())
            hm = build_heightmap(frame, self.config)
        except EndOfRecording as exc:
            self.views.heightmap = None  # as for a lost camera: the container changed since
            self.playback_ended("container", exc)
            return False
        except (SourceError, ValueError) as exc:
            # The container has changed since its last capture: that height map and the plan made on
            # it are stale (a skip once planned the next item onto the spot of the one just placed).
            self.views.heightmap = None
            self.journal.write(ev.ERROR, camera="container", message=str(exc))
            return False
        self.views.container_frame, self.views.heightmap = frame, hm
        s = self.journal.state
        index = self._record("container", frame)
        self.journal.write(ev.CONTAINER_CAPTURE, step=s.step, container=s.container, container_frame=index,
                           occupancy=s.occupancy)
        return True

    def check_placement(self, planned: Placement, planned_on: HeightMap | None) -> bool:
        """After a confirm and the capture that followed it: where the item was seen, against the plan
        made on ``planned_on`` (journalled as ``placement_checked``; nothing without that height map).

        False when it was not seen where proposed: the fold's phase is ``MISPLACED``, and the next item
        waits for Accept or Re-check (``recheck_placement``)."""
        self._checking = (planned, planned_on)
        after = self.views.heightmap
        if planned_on is None or after is None or planned_on.shape != after.shape:
            return True  # a reconfigured grid: the two maps do not compare
        cc = self.config.container_camera
        obs = check_placement(planned_on, after, Item(planned.w_m, planned.h_m, planned.d_m), planned,
                              self.config.placement_check, imager_positions(cc.T, cc.baseline_m))
        self.journal.write(ev.PLACEMENT_CHECKED, step=self.journal.state.step, **ev.check_fields(obs))
        return bool(obs)

    def recheck_placement(self) -> bool:
        """After a Re-check and its capture: the last confirmed item checked again (``check_placement``)."""
        return self.check_placement(*self._checking)

    def carry_on(self) -> None:
        """After the container was captured: the next good (``next_good``), or plan the held one again."""
        self.cancel_take()  # a take is decided again on the crate as it is now
        if self.journal.state.need_item:
            self.next_good()
        else:
            self.measure_and_plan()

    def next_item(self) -> None:
        name = self.hooks.present_item()
        self.views.measurement = None
        self.journal.write(ev.ITEM_PRESENTED, step=self.journal.state.step + 1, name=name)  # the step it starts
        self.measure_and_plan()

    def playback_ended(self, camera: str, exc: EndOfRecording) -> None:
        self.journal.write(ev.END_OF_RECORDING, camera=camera, frames=exc.frames, message=str(exc))

    def look(self) -> tuple[DepthFrame, ObjectMeasurement, float]:
        """A picker frame and its measurement (frame, measurement, seconds), not journalled yet.

        Raises SourceError (EndOfRecording) when the picker camera gives none: ``picker_failed``.
        """
        frame = self._checks("picker", self.source.picker_frame())
        t0 = time.perf_counter()
        m = measure_object(frame, self.config)
        measure_s = time.perf_counter() - t0
        self.views.picker_frame, self.views.measurement = frame, m
        return frame, m, measure_s

    def picker_failed(self, exc: SourceError) -> None:
        if isinstance(exc, EndOfRecording):
            self.playback_ended("picker", exc)
        else:
            self.journal.write(ev.ERROR, camera="picker", message=str(exc))

    def measure_and_plan(self, looked: tuple[DepthFrame, ObjectMeasurement, float] | None = None) -> None:
        """Measure the held item (or use ``looked``, a ``look`` not yet journalled), then plan it."""
        if looked is None:
            try:
                looked = self.look()
            except SourceError as exc:
                self.picker_failed(exc)
                return
        frame, m, measure_s = looked
        index = self._record("picker", frame)
        self.journal.write(ev.MEASUREMENT, step=self.journal.state.step, picker_frame=index,
                           **ev.measurement_fields(m), time_s=measure_s)
        if not m:
            return
        if self.views.heightmap is None and not self.capture_container():
            return  # no plan without a current view of the container
        s = self.journal.state
        item = Item.from_measurement(m, s.item_name)
        t0 = time.perf_counter()
        # Told the order's goods still to come (or the session's knowledge); with a shelf, its decision.
        p, decision = plan_held(s, self.views.heightmap, item, self._plan, self._knowledge, self._rng_seed)
        self._write_plan(p, decision, time.perf_counter() - t0)

    def _write_plan(self, p: Placement, decision, decision_s: float) -> None:
        """Journal a plan (and the shelf's decision it came with, if any)."""
        s = self.journal.state
        if p is not None:
            p = replace(p, decision_s=decision_s, planner=p.planner or self._planner_name)
            self.journal.write(ev.PLAN, step=s.step, container_frame=s.container_frame, seed=self._rng_seed,
                               **ev.placement_fields(p))
        if decision is not None:
            self.journal.write(ev.SHELF_DECISION, step=s.step, action=decision.action, slot=decision.slot,
                               reason=decision.reason)

    # -- orders and the staging shelf -------------------------------------------------------------
    def start_order(self) -> None:
        """The next order given to the station (``order_started``), its goods fed to a simulated picker;
        none left: the order is not known (it ends with the operator's "Order complete")."""
        if self._orders:
            order = self._orders.pop(0)
            self.journal.write(ev.ORDER_STARTED, order=order.name,
                               goods=ev.goods_list(order.items))
            self.shelf.feed(order.items)

    def next_good(self) -> None:
        """What comes after a good was placed, shelved or skipped: a shelf item (``decide_take``), the
        end of the order when no more goods come and the shelf is empty, else the next item."""
        s = self.journal.state
        if s.order.progress.on_shelf():
            if self.views.heightmap is None and not self.capture_container():
                return  # a lost camera: Retry decides again
            s = self.journal.state
            t0 = time.perf_counter()
            d = plan_take(s, self.views.heightmap, self._plan, self._knowledge, self._rng_seed)
            if d is not None and d.action == "take":
                name = s.order.progress.shelf[d.slot].name
                self.journal.write(ev.TAKE_FROM_SHELF, step=s.step + 1, slot=d.slot, name=name)  # the step it starts
                self.shelf.take(d.slot)
                self._write_plan(d.placement, d, time.perf_counter() - t0)
                return
            if d is not None:  # the order ends and no shelf item fits this crate
                self._write_plan(None, d, 0.0)
                return
        if self.journal.state.order.closing and not self.journal.state.order.progress.on_shelf():
            self.complete_order()
            return
        self.next_item()

    def complete_order(self) -> None:
        """Close the order's last crate and start the next order in an empty crate."""
        s = self.journal.state
        self.journal.write(ev.ORDER_COMPLETE, order=s.order.number, crates=s.order.progress.crates_used,
                           occupancy=s.occupancy, items=len(s.placed))
        if s.placed:
            self.hooks.new_container()
        self.start_order()
        if self.capture_container():
            self.carry_on()

    def cancel_take(self) -> None:
        """A command while a take is proposed: the item stays on its slot (``take_cancelled``)."""
        s = self.journal.state
        if s.order.taking is not None:
            self.shelf.untake(s.order.taking)
            self.journal.write(ev.TAKE_CANCELLED, step=s.step, slot=s.order.taking)
