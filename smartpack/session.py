"""The Station: the packing cycle as a state machine, shared by the dashboard and the CLI.

await item -> measure -> plan -> await placement -> confirm -> re-capture -> record step -> ...

Every operator command is a method that returns a ``StationState`` snapshot. Commands are
serialised by one lock, and ``confirm`` carries the step it confirms, so two clients pressing at
the same moment confirm the step once. The library knows nothing of the UI: the dashboard draws
snapshots and calls these methods from worker threads.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any

from smartpack.domain import Item, Placement
from smartpack.geometry import DepthFrame
from smartpack.heightmap import HeightMap, build_heightmap
from smartpack.measure import ObjectMeasurement, measure_object
from smartpack.planning import get_planner
from smartpack.planning.knowledge import Knowledge
from smartpack.recording import measurement_fields, placement_fields
from smartpack.sources.base import EndOfRecording, FrameSource, SourceError
from smartpack.station import StationConfig

# Phases of the cycle.
AWAIT_ITEM = "await_item"  # nothing measurable in the picker camera yet (or a measurement error)
PLANNED = "planned"  # a placement is proposed: waiting for the operator to place and confirm
NO_PLACEMENT = "no_placement"  # the item fits nowhere: skip it or start a new container
CAMERA_LOST = "camera_lost"  # a camera stopped delivering (a fault: reconnect it, then retry)
PLAYBACK_ENDED = "playback_ended"  # a played-back recording has no more frames: the session is over


@dataclass(frozen=True)
class PlacedItem:
    """An item the operator confirmed, at its planned pose (container frame, metres, radians)."""

    step: int
    name: str
    w_m: float
    h_m: float
    d_m: float
    x_m: float
    y_m: float
    z_bottom_m: float
    yaw_rad: float

    @property
    def volume_m3(self) -> float:
        return self.w_m * self.h_m * self.d_m


@dataclass(frozen=True)
class StepRecord:
    """One confirmed step, for the occupancy and decision-time plot."""

    step: int
    container: int
    occupancy: float
    decision_s: float


@dataclass(frozen=True)
class StationState:
    """A snapshot of the station for drawing; every field is immutable."""

    version: int
    """Increments on every change."""
    step: int
    """The step being worked on: the number of confirmed placements so far in this session."""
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


@dataclass
class _Mutable:
    step: int = 0
    container: int = 1
    phase: str = AWAIT_ITEM
    message: str = ""
    item_name: str = ""
    picker_frame: DepthFrame | None = None
    container_frame: DepthFrame | None = None
    measurement: ObjectMeasurement | None = None
    heightmap: HeightMap | None = None
    placement: Placement | None = None
    placed: list[PlacedItem] = field(default_factory=list)
    history: list[StepRecord] = field(default_factory=list)
    picker_index: int = -1
    container_index: int = -1
    need_item: bool = True
    """The held item was placed or set aside: the next one is to be presented."""


class Station:
    """The packing station (module docstring).

    Args:
        config: the station configuration in force.
        source: the two cameras (simulated, recorded or live).
        recorder: the session recorder (``smartpack.recording.SessionRecorder``), or None to record nothing.
        planner: a planner name; default ``config.planning.planner``.
    """

    def __init__(self, config: StationConfig, source: FrameSource, recorder: Any = None, planner: str | None = None,
                 rng: int | None = 0):
        self.config = config
        self.source = source
        self.recorder = recorder
        self.planner_name = planner or config.planning.planner
        self._plan = get_planner(self.planner_name)
        self._rng_seed = rng
        # The assortment the planner looks ahead with, fixed for the session (session_start records it,
        # and replay plans with it): the source's when it knows it (the simulator's catalog, a
        # recorded session's), else the configured one (planning.goods_m).
        self.goods: tuple[Item, ...] = tuple(source.goods) or config.planning.goods()
        # What smart looks ahead with: the recorded goods, else the configured order or goods_m with frequencies.
        self.knowledge = Knowledge.assortment(source.goods) if source.goods else config.planning.knowledge()
        self._lock = threading.RLock()
        self._s = _Mutable()
        self._version = 0
        self._listeners: list = []
        size = config.container.inner_size_m
        self._volume_m3 = size[0] * size[1] * size[2]

    # -- observers ------------------------------------------------------------------------------
    def subscribe(self, callback) -> None:
        """Call ``callback(state)`` after every change (from the thread that made it)."""
        self._listeners.append(callback)

    def state(self) -> StationState:
        with self._lock:
            s = self._s
            return StationState(
                version=self._version, step=s.step, container=s.container, phase=s.phase, message=s.message,
                item_name=s.item_name, picker_frame=s.picker_frame, container_frame=s.container_frame,
                measurement=s.measurement, heightmap=s.heightmap, placement=s.placement, placed=tuple(s.placed),
                history=tuple(s.history), occupancy=self._occupancy(),
                session_path=str(getattr(self.recorder, "path", "")),
            )

    def _changed(self) -> StationState:
        self._version += 1
        snapshot = self.state()
        for callback in list(self._listeners):
            callback(snapshot)
        return snapshot

    def _occupancy(self) -> float:
        return sum(p.volume_m3 for p in self._s.placed) / self._volume_m3

    def _log(self, event: str, **fields) -> None:
        if self.recorder is not None:
            self.recorder.log(event, **fields)

    def _record(self, camera: str, frame: DepthFrame) -> int:
        return self.recorder.record_frame(camera, frame) if self.recorder is not None else -1

    def reconfigure(self, config: StationConfig) -> StationState:
        """Adopt a new configuration (e.g. a calibrated container camera), then capture and plan again."""
        with self._lock:
            self.config = config
            size = config.container.inner_size_m
            self._volume_m3 = size[0] * size[1] * size[2]
            self._log("reconfigure", station_toml=config.to_toml())
            return self._container_changed("configuration updated")

    def close(self) -> None:
        """End the session: close the recording (the source belongs to the caller)."""
        with self._lock:
            if self.recorder is not None:
                self.recorder.close()

    # -- the cycle ------------------------------------------------------------------------------
    def start(self) -> StationState:
        """Capture the container, present the first item, measure and plan."""
        with self._lock:
            self._log("session_start", source=self.source.name, planner=self.planner_name,
                      goods=[[g.w_m, g.h_m, g.d_m] for g in self.goods])
            if self._capture_container():
                self._next_item()
            return self._changed()

    def _continue(self) -> None:
        """After the container was captured: present the next item, or plan the held one again."""
        if self._s.need_item:
            self._next_item()
        else:
            self._measure_and_plan()

    def _ended(self) -> bool:
        """The playback ended: every command needs a frame the recording does not have, so none
        changes anything (no undo that could never be followed by a capture)."""
        return self._s.phase == PLAYBACK_ENDED

    def retry(self) -> StationState:
        """Measure the held item again (and re-capture the container if the camera was lost)."""
        with self._lock:
            if self._ended():
                return self.state()
            if self._s.phase == CAMERA_LOST:
                if self._capture_container():
                    self._continue()
            else:
                self._measure_and_plan()
            return self._changed()

    def poll(self) -> StationState | None:
        """While waiting for an item, look again; returns the new state if anything changed."""
        with self._lock:
            if self._s.phase != AWAIT_ITEM:
                return None
            before = self._s.measurement.code if self._s.measurement else None
            # An empty look is recorded only when its outcome changes: waiting must not flood the journal.
            self._measure_and_plan(record_failure=False, failure_changed_from=before)
            if self._s.phase == AWAIT_ITEM and self._s.measurement and self._s.measurement.code == before:
                return None
            return self._changed()

    def confirm(self, step: int) -> StationState:
        """The operator placed the item of ``step``; a stale or repeated confirmation changes nothing."""
        with self._lock:
            s = self._s
            if step != s.step or s.phase != PLANNED or not s.placement:
                self._log("confirm_refused", step=step, current_step=s.step, phase=s.phase)
                # Said to the caller only: on the screens the operator's instruction stays (a double-click).
                return replace(self.state(), message=f"step {step} is not awaiting confirmation "
                                                     f"(current step {s.step}, {s.phase})")
            p = s.placement
            self._simulated_operator("place", p)
            placed = PlacedItem(s.step, s.item_name, p.w_m, p.h_m, p.d_m, p.x_m, p.y_m, p.h_thres_m, p.yaw_rad)
            s.placed.append(placed)
            self._log("confirm", step=s.step, container=s.container, name=s.item_name)
            s.history.append(StepRecord(s.step, s.container, self._occupancy(), p.decision_s))
            s.step += 1
            s.need_item = True
            return self._container_changed(f"step {placed.step} confirmed ({placed.name or 'item'})")

    def _stale(self, command: str, seen_version: int | None) -> bool:
        """A command pressed on a state that has changed since (a double-click, a second browser):
        journalled and ignored."""
        if seen_version is None or seen_version == self._version:
            return False
        self._log(f"{command}_refused", seen_version=seen_version, version=self._version, step=self._s.step)
        return True

    def skip(self, seen_version: int | None = None) -> StationState:
        """Set the held item aside and present the next one. ``seen_version``: the ``StationState.version``
        the operator acted on; a press on an older state changes nothing (as for ``confirm``)."""
        with self._lock:
            if self._stale("skip", seen_version) or self._ended():
                return self.state()
            skipped = self._s.item_name or "item"
            self._log("skip", step=self._s.step, name=self._s.item_name)
            self._next_item()
            self._s.message = f"skipped {skipped}. {self._s.message}"
            return self._changed()

    def new_container(self, seen_version: int | None = None) -> StationState:
        """Close this container and start an empty one; the held item is planned again.

        ``seen_version``: as for ``skip``."""
        with self._lock:
            if self._stale("new_container", seen_version) or self._ended():
                return self.state()
            s = self._s
            self._log("new_container", closed=s.container, occupancy=self._occupancy(), items=len(s.placed))
            self._simulated_operator("new_container")
            s.container += 1
            s.placed.clear()
            return self._container_changed(f"container {s.container} started")

    def undo(self, seen_version: int | None = None) -> StationState:
        """Take the last confirmed item back out; the held item is planned again.

        ``seen_version``: as for ``skip``."""
        with self._lock:
            if self._stale("undo", seen_version) or self._ended():
                return self.state()
            s = self._s
            if not s.placed:
                s.message = "nothing to undo in this container"
                return self._changed()
            last = s.placed.pop()
            self._simulated_operator("remove_last")
            self._log("undo", step=last.step, name=last.name)
            s.history = [h for h in s.history if h.step != last.step]
            return self._container_changed(f"undid step {last.step} ({last.name or 'item'})")

    # -- internals (called with the lock held) ------------------------------------------------------
    def _simulated_operator(self, action: str, *args) -> None:
        """On the simulated station its operator does what the real one did (place, remove, swap crate)."""
        hook = getattr(self.source, action, None)
        if hook is not None:
            hook(*args)

    def _container_changed(self, done: str) -> StationState:
        """Capture the container again, carry on with the item, and say what was done."""
        if self._capture_container():
            self._continue()
        self._s.message = f"{done}. {self._s.message}"
        return self._changed()

    def _next_item(self) -> None:
        self._s.need_item = False
        present = getattr(self.source, "present_item", None)
        self._s.item_name = present() if present is not None else ""
        if self._s.item_name:
            self._log("item_presented", step=self._s.step, name=self._s.item_name)
        self._measure_and_plan()

    def _capture_container(self) -> bool:
        s = self._s
        try:
            frame = self.source.container_frame()
            hm = build_heightmap(frame, self.config)
        except EndOfRecording as exc:
            self._playback_ended("container", exc)
            s.heightmap, s.placement = None, None  # as for a lost camera: the container changed since
            return False
        except (SourceError, ValueError) as exc:
            s.phase, s.message = CAMERA_LOST, f"container camera: {exc}"
            # The container has changed since its last capture: that height map and the plan made on
            # it are stale (a skip once planned the next item onto the spot of the one just placed).
            s.heightmap, s.placement = None, None
            self._log("error", camera="container", message=str(exc))
            return False
        s.container_frame, s.heightmap = frame, hm
        s.container_index = self._record("container", frame)
        self._log("container_capture", step=s.step, container=s.container, container_frame=s.container_index,
                  occupancy=self._occupancy())
        return True

    def _playback_ended(self, camera: str, exc: EndOfRecording) -> None:
        s = self._s
        placed, containers = len(s.history), len({h.container for h in s.history})
        s.phase, s.placement = PLAYBACK_ENDED, None
        s.message = (f"playback ended: {placed} item{'s' * (placed != 1)} placed"
                     + (f" in {containers} containers" if containers > 1 else "")
                     + f"; the {camera} recording has no more frames ({exc.frames} played)")
        self._log("end_of_recording", camera=camera, frames=exc.frames, message=str(exc))

    def _measure_and_plan(self, record_failure: bool = True, failure_changed_from: int | None = None) -> None:
        s = self._s
        try:
            frame = self.source.picker_frame()
        except EndOfRecording as exc:
            self._playback_ended("picker", exc)
            return
        except SourceError as exc:
            s.phase, s.message, s.placement = CAMERA_LOST, f"picker camera: {exc}", None
            self._log("error", camera="picker", message=str(exc))
            return
        t0 = time.perf_counter()
        m = measure_object(frame, self.config)
        measure_s = time.perf_counter() - t0
        s.picker_frame, s.measurement = frame, m
        if not m and not record_failure and m.code == failure_changed_from:
            return
        s.picker_index = self._record("picker", frame)
        self._log("measurement", step=s.step, picker_frame=s.picker_index, **measurement_fields(m), time_s=measure_s)
        if not m:
            s.phase, s.placement = AWAIT_ITEM, None
            s.message = f"measurement {m.code}: {m.reason}"
            return
        if s.heightmap is None and not self._capture_container():
            return  # no plan without a current view of the container
        item = Item.from_measurement(m, s.item_name)
        t0 = time.perf_counter()
        told = self.knowledge.without([*s.placed, item])  # an order: the items not yet placed
        p = self._plan(s.heightmap, item, self.config.planning, rng=self._rng_seed, goods=told)
        p = replace(p, decision_s=time.perf_counter() - t0)
        s.placement = p
        self._log("plan", step=s.step, container_frame=s.container_index, seed=self._rng_seed,
                  **placement_fields(replace(p, planner=p.planner or self.planner_name)))
        if p:
            s.phase = PLANNED
            s.message = f"place {s.item_name or 'the item'} as shown, then confirm"
        else:
            s.phase, s.message = NO_PLACEMENT, f"no feasible placement: {p.reason}"


def placement_box_corners(p: Placement | PlacedItem) -> list[tuple[float, float]]:
    """(4,) footprint corners (x, y) in the container frame, metres."""
    w, h = p.w_m, p.h_m
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    return [(p.x_m + c * u - s * v, p.y_m + s * u + c * v) for u, v in ((-w / 2, -h / 2), (w / 2, -h / 2),
                                                                          (w / 2, h / 2), (-w / 2, h / 2))]
