"""The one fold of the journal: ``events -> SessionState``.

``fold_event(state, record)`` is the session's transition function: the live ``Station`` folds
every event it writes with it, and replay, review and the export summary fold a recorded journal
with it, so all of them hold the same state after the same events (the same step, containers,
placed items, phase and operator message).

Each event type has one function in ``FOLDS`` (registered with ``@folds(name)``). A new event (a
placement check, a staging-shelf move) is its name in ``schema.py``, one such function here, and
a row in docs/recordings.md; the Station writes it (``JournalWriter`` refuses one the fold lacks).
A recorded event with no function is kept out of the state with a ``Note`` (a journal from a newer
station still reads); so is an event whose fields cannot be read (``Note.damage``), and the state
stays as it was before it. Pure: no I/O, no clock, no frames (the state names frames by their index
in ``picker.db3`` / ``container.db3``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, replace

from smartpack.domain import Item, PlacedItem, Placement
from smartpack.journal import schema as ev
from smartpack.journal.order_state import OrderState
from smartpack.measure import ObjectMeasurement
from smartpack.placement_check import PlacementObservation
from smartpack.station import StationConfig, loads_config

# Phases of the packing cycle.
AWAIT_ITEM = "await_item"  # nothing measurable in the picker camera yet (or a measurement error)
PLANNED = "planned"  # a placement is proposed: waiting for the operator to place and confirm
NO_PLACEMENT = "no_placement"  # the item fits nowhere: skip it or start a new container
CAMERA_LOST = "camera_lost"  # a camera stopped delivering (a fault: reconnect it, then retry)
PLAYBACK_ENDED = "playback_ended"  # a played-back recording has no more frames: the session is over
MISPLACED = "misplaced"  # the check saw the confirmed item elsewhere, or not at all: Accept as placed, or fix, Re-check


@dataclass(frozen=True)
class StepRecord:
    """One confirmed step (its item placed), for the occupancy and decision-time plot."""

    step: int
    container: int
    occupancy: float
    decision_s: float


@dataclass(frozen=True)
class Attempt:
    """One measurement of an item and what became of it (a row of the export's summary)."""

    seq: int
    step: int
    container: int
    name: str
    measurement: ObjectMeasurement
    measure_s: float | None
    """Time Algorithm 1 took, seconds (None when not recorded)."""
    plan: Placement | None = None
    plan_seq: int | None = None
    plan_seed: int = ev.DEFAULT_SEED
    """The planner's rng seed of the plan."""
    outcome: str = ""
    """"measurement failed", "proposed", "no placement: <reason>", "placed", "skipped" or "undone"; with
    orders also "shelved", "left on the shelf" (a take not done), "returned" (held when its order ended)."""
    placed_t: float | None = None
    """Unix time of its confirmation (None: not placed)."""
    occupancy_after: float | None = None
    """The container's occupancy at the first capture after it was placed."""
    check: PlacementObservation | None = None
    """Where it was seen after it was placed, against the plan (the last ``placement_checked``); None: not checked."""
    check_seq: int | None = None
    accepted: bool = False
    """The operator accepted it where the check saw it (``placement_accepted``): that pose is its placement."""
    shelf_slot: int | None = None
    """The shelf slot (from 0) the item was put on (outcome "shelved") or taken from (``take_from_shelf``)."""


@dataclass(frozen=True)
class Capture:
    """A capture of the container (``container_capture``)."""

    seq: int
    t: float
    step: int
    container: int
    occupancy: float | None
    """As recorded: placed volume / L x W x H_max."""


@dataclass(frozen=True)
class ClosedContainer:
    """A container the operator closed (``new_container``, ``order_complete``)."""

    container: int
    occupancy: float | None
    """As recorded when it was closed."""
    items: int | None
    placed: tuple[PlacedItem, ...]
    order: int = 1
    """The order (1-based count in the session) the container was packed for."""


@dataclass(frozen=True)
class Fault:
    """A camera that stopped delivering (``error``)."""

    seq: int
    camera: str
    message: str


@dataclass(frozen=True)
class Note:
    """An event the fold kept out of the state: unknown (from a newer station) or damaged."""

    seq: int
    event: str
    text: str
    damage: bool = False

    def __str__(self) -> str:
        return self.text


@dataclass(frozen=True)
class SessionEnd:
    """The recorder's ``session_end``: the session was closed, on an error or cleanly."""

    error: str | None
    frames: tuple[tuple[str, int], ...] = ()
    """(camera, frames recorded) pairs."""


@dataclass(frozen=True)
class SessionState:
    """What the journal says of a session after some of its events (every field immutable)."""

    config: StationConfig | None
    """The configuration in force (station.toml, then each ``reconfigure``); None when not known."""
    source: str = ""
    planner: str = ""
    goods: tuple[Item, ...] | None = None
    """The assortment the planner was told (``session_start``); None when not recorded."""
    step: int = 0
    """The step being worked on: each item presented is a new step, numbered from 1 (0 before the
    first); a skip, a new container or an undo keeps or moves on from it as the held item does
    (docs/architecture.md, "Steps"). Recorded events' own ``step`` fields are not read: journals
    written before this numbering counted confirmed placements."""
    container: int = 1
    """1-based count of containers."""
    phase: str = AWAIT_ITEM
    done: str = ""
    """What the operator's last command did ("step 3 confirmed (tea)"), said before ``status``."""
    status: str = ""
    """The cycle's latest word: the proposal, a measurement error, a lost camera."""
    settled: bool = False
    """The cycle has come to rest (a plan, a failed measurement, a lost camera, the end of a playback):
    the next capture or measurement comes from a new command."""
    item_name: str = ""
    need_item: bool = True
    """The held item was placed or set aside: the next one is to be presented."""
    measurement: ObjectMeasurement | None = None
    """The last measurement of the held item."""
    placement: Placement | None = None
    """The proposal awaiting confirmation (or the failed plan, or the one a misplaced item missed); None
    when there is none."""
    observed: PlacementObservation | None = None
    """The placement check of the item just confirmed, while it waits for Accept or Re-check (``MISPLACED``)."""
    picker_frame: int | None = None
    """Index of the last measured picker frame in picker.db3."""
    container_frame: int | None = None
    """Index of the last captured container frame in container.db3."""
    placed: tuple[PlacedItem, ...] = ()
    """The items in the current container, in order."""
    history: tuple[StepRecord, ...] = ()
    """Every confirmed step of the session not undone."""
    attempts: tuple[Attempt, ...] = ()
    attempt_open: bool = False
    """``attempts[-1]`` is the held item's (no item was presented since)."""
    captures: tuple[Capture, ...] = ()
    closed: tuple[ClosedContainer, ...] = ()
    faults: tuple[Fault, ...] = ()
    notes: tuple[Note, ...] = ()
    end: SessionEnd | None = None
    """Set when the last event folded is ``session_end``."""
    order: OrderState = OrderState()
    """The open order: its progress, its shelf, the open crate's moves (``journal.order_folds``)."""
    events: int = 0
    seq: int = -1
    """The ``seq`` of the last event folded."""
    t_first: float | None = None
    t_last: float | None = None

    @property
    def message(self) -> str:
        """The operator's message, as the station shows it."""
        if self.done and self.status:
            return f"{self.done}. {self.status}"
        return self.done or self.status

    @property
    def occupancy(self) -> float:
        """Placed item volume (as measured) / container L x W x H_max; NaN with no configuration."""
        if self.config is None:
            return math.nan
        return sum(p.volume_m3 for p in self.placed) / math.prod(self.config.container.inner_size_m)

    @property
    def measured(self) -> Attempt | None:
        """The attempt whose measurement the last event folded is (None: it was no measurement)."""
        a = self.attempts[-1] if self.attempt_open else None
        return a if a is not None and a.seq == self.seq else None

    @property
    def checked(self) -> Attempt | None:
        """The attempt whose placement check the last event folded is (None: it was no check)."""
        a = self.attempts[-1] if self.attempt_open else None
        return a if a is not None and a.check_seq == self.seq else None

    @property
    def planned(self) -> Attempt | None:
        """The attempt whose plan the last event folded is (None: it was no plan)."""
        a = self.attempts[-1] if self.attempt_open else None
        return a if a is not None and a.plan_seq == self.seq else None

    @property
    def ended_cleanly(self) -> bool:
        """The journal ends with ``session_end`` naming no error (the recorder was closed, not killed)."""
        return self.end is not None and self.end.error is None

    @property
    def end_error(self) -> str | None:
        return None if self.end is None else self.end.error


class Damaged(ValueError):
    """An event whose fields cannot be read (one-line reason, naming its seq)."""


Fold = Callable[[SessionState, dict], SessionState]
FOLDS: dict[str, Fold] = {}
"""Event name -> its transition."""
AfterFold = Callable[[SessionState, SessionState, dict], SessionState]
AFTER: dict[str, AfterFold] = {}
"""Event name -> what it does to the order too: ``(state before, state after its transition, record)``
(``journal.order_folds``: a confirm, skip, undo or new container also steps the order)."""


def folds(*events: str) -> Callable[[Fold], Fold]:
    """Register the decorated function as the transition of ``events``."""

    def register(fn: Fold) -> Fold:
        for name in events:
            if name in FOLDS:
                raise ValueError(f"journal fold: event {name!r} has a transition already ({FOLDS[name].__name__})")
            FOLDS[name] = fn
        return fn

    return register


def also_folds(*events: str) -> Callable[[AfterFold], AfterFold]:
    """Register the decorated function as what ``events`` do to the order after their transition."""

    def register(fn: AfterFold) -> AfterFold:
        for name in events:
            if name in AFTER:
                raise ValueError(f"journal fold: event {name!r} has an order transition already "
                                 f"({AFTER[name].__name__})")
            AFTER[name] = fn
        return fn

    return register


def fold_event(state: SessionState, record: dict) -> SessionState:
    """``state`` after ``record`` (a journal line as ``read_journal`` returns it)."""
    event, seq = record.get("event"), record.get("seq")
    t = record.get("t")
    base = replace(state, events=state.events + 1, seq=seq, end=None, t_last=t,
                   t_first=state.t_first if state.events else t)
    if state.events == 0 and (event != ev.JOURNAL or record.get("format") != ev.JOURNAL_FORMAT):
        return _noted(base, record, f"line 1 is not a format {ev.JOURNAL_FORMAT} journal header "
                                    f"(event {event!r}, format {record.get('format')!r})", damage=True)
    fn = FOLDS.get(event)
    if fn is None:
        return _noted(base, record, f"journal seq {seq}: unknown event {event!r}, ignored")
    try:
        after = fn(base, record)
        return AFTER[event](base, after, record) if event in AFTER else after
    except Damaged as exc:
        return _noted(base, record, str(exc), damage=True)
    except (TypeError, ValueError, KeyError) as exc:
        return _noted(base, record, f"journal seq {seq}: {event}: {exc}", damage=True)


def initial_state(config: StationConfig | None) -> SessionState:
    """The state before the first event, with ``config`` (the session's station.toml) in force."""
    slots = config.shelf.slots if config is not None else 0
    return SessionState(config=config, order=OrderState.start(1, slots, 1))


def fold(records: Iterable[dict], config: StationConfig | None = None) -> SessionState:
    """The state after every record of ``records``."""
    state = initial_state(config)
    for record in records:
        state = fold_event(state, record)
    return state


def walk(records: Iterable[dict], config: StationConfig | None = None) -> Iterator[tuple[dict, SessionState]]:
    """(record, the state after it) for every record, in order."""
    state = initial_state(config)
    for record in records:
        state = fold_event(state, record)
        yield record, state


def _noted(state: SessionState, record: dict, text: str, damage: bool = False) -> SessionState:
    return replace(state, notes=(*state.notes, Note(record.get("seq"), str(record.get("event")), text, damage)))


# --- reading fields ------------------------------------------------------------------------------


def _where(rec: dict) -> str:
    return f"journal seq {rec.get('seq')}: {rec.get('event')}"


def _number(rec: dict, key: str) -> float:
    """A float field; null or absent -> NaN."""
    v = rec.get(key)
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise Damaged(f"{_where(rec)} {key} must be a number or null, got {v!r}")
    return float(v)


def _frame_index(rec: dict, key: str) -> int:
    index = rec.get(key)
    # The recorder writes every frame before the event that names it, so -1 (not recorded) never
    # comes from a session recorder either.
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise Damaged(f"{_where(rec)} {key} must be a frame index (0 or more), got {index!r}")
    return index


def _require(rec: dict, keys: tuple[str, ...]) -> None:
    for key in keys:
        if key not in rec:
            raise Damaged(f"{_where(rec)} lacks {key}")
        _number(rec, key)


def _integer(rec: dict, key: str, default: int | None = None) -> int:
    v = rec.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise Damaged(f"{_where(rec)} {key} must be an integer, got {rec.get(key)!r}")
    return v


def _text(rec: dict, key: str) -> str:
    return str(rec.get(key) or "")


def parse_goods(value, rec: dict) -> tuple[Item, ...]:
    """``session_start``'s ``goods``: ``[w_m, h_m, d_m]`` lists."""
    try:
        return tuple(Item(float(w), float(h), float(d)) for w, h, d in value)
    except (TypeError, ValueError) as exc:
        raise Damaged(f"journal seq {rec.get('seq')}: session_start goods must be [w_m, h_m, d_m] lists "
                      f"({exc})") from None


def _after_command(state: SessionState, done: str, **changes) -> SessionState:
    """An operator's command: what it did is said before whatever the cycle says next; the held
    item's proposal is gone (placed, set aside, or made on a container that changed since)."""
    return replace(state, done=done, status="", phase=AWAIT_ITEM, placement=None, observed=None, settled=False,
                   **changes)


def _cycle_step(state: SessionState) -> SessionState:
    """A step of the cycle (a capture, an item presented, a measurement, a camera lost, the end of a
    playback). One that comes after the cycle came to rest, with no command between, was a retry or a
    poll in a journal from before those were written: the last command's word is gone, as from the
    live view."""
    return replace(state, done="", settled=False) if state.settled else state


def _settle(state: SessionState, **changes) -> SessionState:
    return replace(state, settled=True, **changes)


def _last_attempt(state: SessionState, **changes) -> SessionState:
    """``state`` with the held item's attempt changed (nothing when no attempt is open)."""
    if not state.attempt_open:
        return state
    return replace(state, attempts=(*state.attempts[:-1], replace(state.attempts[-1], **changes)))


# --- the transitions -----------------------------------------------------------------------------


@folds(ev.JOURNAL, ev.CONFIRM_REFUSED, *ev.STALE_REFUSED, *ev.CHECK_REFUSED)
def _nothing_changes(state: SessionState, rec: dict) -> SessionState:
    """The header, and presses on a state that was gone (journalled, and refused)."""
    return state


@folds(ev.SESSION_START)
def _session_start(state: SessionState, rec: dict) -> SessionState:
    state = replace(state, source=_text(rec, "source"), planner=_text(rec, "planner"), settled=False)
    if rec.get("goods") is None:
        return state
    try:
        return replace(state, goods=parse_goods(rec["goods"], rec))
    except Damaged as exc:
        return _noted(state, rec, str(exc), damage=True)


@folds(ev.ITEM_PRESENTED)
def _item_presented(state: SessionState, rec: dict) -> SessionState:
    return replace(_cycle_step(state), item_name=_text(rec, "name"), need_item=False, measurement=None,
                   attempt_open=False, step=state.step + 1, observed=None)


@folds(ev.MEASUREMENT)
def _measurement(state: SessionState, rec: dict) -> SessionState:
    index = _frame_index(rec, "picker_frame")
    _require(rec, ev.DECISION_MEASUREMENT_KEYS)
    code = _integer(rec, "code")
    values = {k: _number(rec, k) for k in ev.MEASUREMENT_KEYS}
    if math.isnan(values["z_bottom_m"]) and not math.isnan(values["d_m"]) and state.config is not None:
        # Journals before z_bottom_m was recorded: the object hung straight below the picker.
        values["z_bottom_m"] = state.config.picker.z_picker_m - values["d_m"]
    m = ObjectMeasurement(code=code, reason=_text(rec, "reason"), round=bool(rec.get("round", False)), **values)
    state = _cycle_step(state)
    if state.need_item:  # a source that names no item (journals before item_presented was always written)
        state = replace(state, item_name="", need_item=False, attempt_open=False, step=state.step + 1)
    time_s = rec.get("time_s")
    attempt = Attempt(rec["seq"], state.step, state.container, state.item_name, m,
                      None if time_s is None else float(time_s), outcome="" if m else "measurement failed")
    state = replace(state, picker_frame=index, measurement=m, attempts=(*state.attempts, attempt), attempt_open=True)
    if not m:
        return _settle(state, phase=AWAIT_ITEM, placement=None, status=f"measurement {m.code}: {m.reason}")
    return state


@folds(ev.PLAN)
def _plan(state: SessionState, rec: dict) -> SessionState:
    index = _frame_index(rec, "container_frame")
    _require(rec, (*ev.DECISION_PLAN_KEYS, *ev.SCORE_KEYS))
    if not isinstance(rec.get("ok"), bool):
        raise Damaged(f"{_where(rec)} ok must be true or false, got {rec.get('ok')!r}")
    seed = _integer(rec, "seed", ev.DEFAULT_SEED)
    values = {k: _number(rec, k) for k in ev.PLACEMENT_KEYS}
    reason = "" if rec["ok"] else (_text(rec, "reason") or "no placement")
    p = Placement(reason=reason, decision_s=_number(rec, "decision_s"), planner=_text(rec, "planner"),
                  knowledge=_text(rec, "knowledge") or "none", rollouts=_integer(rec, "rollouts", 0), **values)
    if not state.attempt_open:
        raise Damaged(f"{_where(rec)} with no measurement of the item before it")
    outcome = "proposed" if p else f"no placement: {rec.get('reason', '')}"
    state = _last_attempt(state, plan=p, plan_seq=rec["seq"], plan_seed=seed, outcome=outcome)
    if p:
        status, phase = f"place {state.item_name or 'the item'} as shown, then confirm", PLANNED
    else:
        status, phase = f"no feasible placement: {p.reason}", NO_PLACEMENT
    return _settle(state, container_frame=index, placement=p, phase=phase, status=status)


@folds(ev.CONTAINER_CAPTURE)
def _container_capture(state: SessionState, rec: dict) -> SessionState:
    index = _frame_index(rec, "container_frame")
    occupancy = rec.get("occupancy")
    occupancy = None if occupancy is None else float(occupancy)
    capture = Capture(rec["seq"], float(rec.get("t") or 0.0), state.step,
                      _integer(rec, "container", state.container), occupancy)
    state = replace(_cycle_step(state), container_frame=index, captures=(*state.captures, capture))
    if state.attempt_open and state.attempts[-1].outcome == "placed" and state.attempts[-1].occupancy_after is None:
        state = _last_attempt(state, occupancy_after=occupancy)
    return state


@folds(ev.CONFIRM)
def _confirm(state: SessionState, rec: dict) -> SessionState:
    p = state.placement
    if not p:
        raise Damaged(f"{_where(rec)} with no proposed placement before it")
    placed = PlacedItem.at(p, state.step, state.item_name)
    after = replace(state, placed=(*state.placed, placed))
    history = (*state.history, StepRecord(state.step, state.container, after.occupancy, p.decision_s))
    after = _last_attempt(after, outcome="placed", placed_t=rec.get("t"))
    how = " by the station (auto-confirm)" if rec.get("auto") is True else ""
    return _after_command(after, f"step {placed.step} confirmed{how} ({placed.name or 'item'})", history=history,
                          need_item=True)


@folds(ev.PLACEMENT_CHECKED)
def _placement_checked(state: SessionState, rec: dict) -> SessionState:
    """The placement check after a confirm: the observed pose goes beside the attempt's plan."""
    for key in ("found", "ok"):
        if not isinstance(rec.get(key), bool):
            raise Damaged(f"{_where(rec)} {key} must be true or false, got {rec.get(key)!r}")
    if not (state.attempt_open and state.attempts[-1].outcome == "placed"):
        raise Damaged(f"{_where(rec)} with no placed item before it")
    obs = PlacementObservation(rec["found"], rec["ok"], reason=_text(rec, "reason"),
                               **{k: _number(rec, k) for k in ev.CHECK_KEYS})
    state = _last_attempt(state, check=obs, check_seq=rec["seq"])
    if obs:
        return replace(state, done=f"{state.done}, placed as proposed" if state.done else "placed as proposed")
    # The next item waits: the operator fixes this one (Re-check) or leaves it as seen (Accept as placed).
    what = "not found in the container" if not obs.found else obs.reason
    return _settle(state, phase=MISPLACED, placement=state.attempts[-1].plan, observed=obs,
                   status=f"{what}: fix it and press Re-check, or Accept as placed")


def _misplaced(state: SessionState, rec: dict) -> Attempt:
    """The attempt of the misplaced item an Accept or Re-check is about (Damaged when there is none)."""
    if state.phase != MISPLACED or state.observed is None or not state.placed:
        raise Damaged(f"{_where(rec)} with no misplaced item before it")
    return state.attempts[-1]


@folds(ev.PLACEMENT_ACCEPTED)
def _placement_accepted(state: SessionState, rec: dict) -> SessionState:
    """The misplaced item stays where it was seen: that pose, not the proposal, is its placement (not
    found: the proposal's, for want of another)."""
    _misplaced(state, rec)
    obs, last = state.observed, state.placed[-1]
    if obs.found:
        last = replace(last, x_m=obs.x_m, y_m=obs.y_m, yaw_rad=obs.yaw_rad, z_bottom_m=max(obs.top_m - last.d_m, 0.0))
    state = _last_attempt(state, accepted=True)
    return _after_command(state, f"step {last.step} accepted as placed ({last.name or 'item'})",
                          placed=(*state.placed[:-1], last))


@folds(ev.PLACEMENT_RECHECK)
def _placement_recheck(state: SessionState, rec: dict) -> SessionState:
    """The operator fixed the misplaced item: the container is captured and the item checked again."""
    last = state.placed[-1] if state.placed else None
    _misplaced(state, rec)
    return replace(state, done=f"step {last.step} re-checked ({last.name or 'item'})", status="", observed=None,
                   settled=False)


@folds(ev.SKIP)
def _skip(state: SessionState, rec: dict) -> SessionState:
    state = _last_attempt(state, outcome="skipped")
    return _after_command(state, f"skipped {state.item_name or 'item'}", need_item=True)


@folds(ev.UNDO)
def _undo(state: SessionState, rec: dict) -> SessionState:
    if not state.placed:
        raise Damaged(f"{_where(rec)} with nothing placed in the container")
    last = state.placed[-1]
    attempts = list(state.attempts)
    for k in range(len(attempts) - 1, -1, -1):
        if attempts[k].step == last.step and attempts[k].outcome == "placed":
            attempts[k] = replace(attempts[k], outcome="undone")
            break
    return _after_command(state, f"undid step {last.step} ({last.name or 'item'})", placed=state.placed[:-1],
                          history=tuple(h for h in state.history if h.step != last.step), attempts=tuple(attempts))


@folds(ev.NOTHING_TO_UNDO)
def _nothing_to_undo(state: SessionState, rec: dict) -> SessionState:
    # Said before the instruction that stands (the held item's proposal is still shown).
    return replace(state, done="nothing to undo in this container", settled=False)


@folds(ev.NEW_CONTAINER)
def _new_container(state: SessionState, rec: dict) -> SessionState:
    occupancy, items = rec.get("occupancy"), rec.get("items")
    closed = ClosedContainer(state.container, None if occupancy is None else float(occupancy),
                             None if items is None else int(items), state.placed)
    return _after_command(state, f"container {state.container + 1} started", container=state.container + 1,
                          placed=(), closed=(*state.closed, closed))


@folds(ev.RECONFIGURE)
def _reconfigure(state: SessionState, rec: dict) -> SessionState:
    """A calibration applied mid-session: every decision after it used it."""
    try:
        config = loads_config(str(rec.get("station_toml") or ""), f"journal seq {rec.get('seq')}: reconfigure")
    except ValueError as exc:
        raise Damaged(str(exc)) from None
    return _after_command(state, "configuration updated", config=config)


@folds(ev.RETRY, ev.POLL)
def _look_again(state: SessionState, rec: dict) -> SessionState:
    """The held item is measured again: what comes next replaces the last word."""
    return replace(state, done="", status="", settled=False)


@folds(ev.ERROR)
def _error(state: SessionState, rec: dict) -> SessionState:
    camera, message = _text(rec, "camera"), _text(rec, "message")
    return _settle(_cycle_step(state), phase=CAMERA_LOST, placement=None, status=f"{camera} camera: {message}",
                   faults=(*state.faults, Fault(rec["seq"], camera, message)))


@folds(ev.END_OF_RECORDING)
def _end_of_recording(state: SessionState, rec: dict) -> SessionState:
    placed, containers = len(state.history), len({h.container for h in state.history})
    status = (f"playback ended: {placed} item{'s' * (placed != 1)} placed"
              + (f" in {containers} containers" if containers > 1 else "")
              + f"; the {_text(rec, 'camera')} recording has no more frames ({rec.get('frames')} played)")
    return _settle(_cycle_step(state), phase=PLAYBACK_ENDED, placement=None, status=status)


@folds(ev.SESSION_END)
def _session_end(state: SessionState, rec: dict) -> SessionState:
    error = rec.get("error")
    frames = rec.get("frames") or {}
    pairs = tuple((str(k), int(v)) for k, v in frames.items()) if isinstance(frames, dict) else ()
    return replace(state, end=SessionEnd(None if error in (None, "") else str(error), pairs))

