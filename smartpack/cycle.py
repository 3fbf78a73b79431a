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
        knowledge: what the planner is told of the goods to come (an order: less what is placed).
    """

    def __init__(self, journal: JournalWriter, source: FrameSource, hooks: SimulatedStation, plan, planner_name: str,
                 rng_seed: int | None, knowledge: Knowledge):
        self.journal = journal
        self.source = source
        self.hooks = hooks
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
        """After the container was captured: present the next item, or plan the held one again."""
        if self.journal.state.need_item:
            self.next_item()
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
        told = self._knowledge.without([*s.placed, item])  # an order: the items not yet placed
        p = self._plan(self.views.heightmap, item, self.config.planning, rng=self._rng_seed, goods=told)
        p = replace(p, decision_s=time.perf_counter() - t0, planner=p.planner or self._planner_name)
        self.journal.write(ev.PLAN, step=s.step, container_frame=s.container_frame, seed=self._rng_seed,
                           **ev.placement_fields(p))
