"""The journal's schema: event names and the fields their records carry (docs/recordings.md).

Every line of ``journal.jsonl`` is ``{"seq": n, "t": unix_seconds, "event": name, **fields}``, SI
units, ``null`` for a value not measured. This module imports nothing of the project but the
domain types, so the recorder, the Station and the fold share it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

JOURNAL_FORMAT = 1
"""Version of the journal schema (the ``journal`` header's ``format``)."""

DEFAULT_SEED = 0
"""The planner's seed when a ``plan`` event names none (the Station's default)."""

# Event names. The writer is named beside each: the Station unless said otherwise.
JOURNAL = "journal"  # the recorder's first line: format, session
SESSION_START = "session_start"  # source, planner, goods
CONTAINER_CAPTURE = "container_capture"  # step, container, container_frame, occupancy
ITEM_PRESENTED = "item_presented"  # step, name (the simulator's picker)
MEASUREMENT = "measurement"  # step, picker_frame, code, reason, MEASUREMENT_KEYS, round, time_s
PLAN = "plan"  # step, container_frame, seed, planner, ok, reason, PLACEMENT_KEYS, decision_s
CONFIRM = "confirm"  # step, container, name
PLACEMENT_CHECKED = "placement_checked"  # step, found, ok, CHECK_KEYS, reason: where it was seen after confirm
PLACEMENT_ACCEPTED = "placement_accepted"  # step, name: the operator left a misplaced item as the check saw it
PLACEMENT_RECHECK = "placement_recheck"  # step, name: the operator fixed a misplaced item; it is checked again
CONFIRM_REFUSED = "confirm_refused"  # step, current_step, phase
CHECK_REFUSED = ("accept_refused", "recheck_refused")  # step, current_step, phase: a stale Accept or Re-check
SKIP = "skip"  # step, name
UNDO = "undo"  # step, name, short (true: taken out after its given order ended, so short)
NOTHING_TO_UNDO = "nothing_to_undo"  # step, container
NEW_CONTAINER = "new_container"  # closed, occupancy, items
RECONFIGURE = "reconfigure"  # station_toml
RETRY = "retry"  # step, phase
POLL = "poll"  # step: a look while waiting for an item whose outcome changed
STALE_REFUSED = ("skip_refused", "undo_refused", "new_container_refused",  # seen_version, version, step
                 "shelve_refused", "order_complete_refused")
ERROR = "error"  # camera, message
END_OF_RECORDING = "end_of_recording"  # camera, frames, message
SESSION_END = "session_end"  # the recorder, on close: frames, error
# Orders and the staging shelf (docs/recordings.md; folded in ``smartpack.journal.order_folds``).
ORDER_STARTED = "order_started"  # order, goods ([w_m, h_m, d_m, name] each; null: not known)
SHELF_DECISION = "shelf_decision"  # step, action (place, shelve, new_crate, take), slot, reason
SHELVED = "shelved"  # step, slot, name, w_m, h_m, d_m: the operator put the held item on the shelf
UNSHELVE = "unshelve"  # step, slot, name, short: Undo of a shelving (the item is back among the goods to
# come; short true: its given order has ended, so it is short)
TAKE_FROM_SHELF = "take_from_shelf"  # step, slot, name: the station proposes the item of that slot next
TAKE_CANCELLED = "take_cancelled"  # step, slot: the proposed take was not done (the item stays on its slot)
ORDER_ENDING = "order_ending"  # order, by (operator, station), returned (the held item's name, or null),
# short (a known order's goods that never came, the held one's among them: [w_m, h_m, d_m, name] each)
ORDER_COMPLETE = "order_complete"  # order, crates, occupancy, items: the order's last crate closed

MEASUREMENT_KEYS = ("w_m", "h_m", "d_m", "phi_rad", "px_m", "py_m", "center_x_m", "center_y_m", "z_bottom_m")
"""A ``measurement`` event's ``ObjectMeasurement`` fields (metres, radians)."""
PLACEMENT_KEYS = ("x_m", "y_m", "yaw_rad", "h_thres_m", "cost", "w_m", "h_m", "d_m")
"""A ``plan`` event's ``Placement`` fields (container frame, metres, radians)."""
CHECK_KEYS = ("x_m", "y_m", "yaw_rad", "top_m", "offset_m", "yaw_error_rad", "top_error_m")
"""A ``placement_checked`` event's ``PlacementObservation`` fields (container frame, metres, radians)."""
# The fields replay re-computes and compares: an event that lacks one cannot be replayed (damage).
DECISION_MEASUREMENT_KEYS = MEASUREMENT_KEYS[:6]
DECISION_PLAN_KEYS = PLACEMENT_KEYS[:4]
SCORE_KEYS = ("cost",)
"""The planner's score: a change that leaves the placement as it was is a note, not a difference."""


def goods_list(items) -> list[list]:
    """``Item``s as ``order_started``'s ``goods`` and ``order_ending``'s ``short``: [w_m, h_m, d_m, name] each."""
    return [[g.w_m, g.h_m, g.d_m, g.name] for g in items]


def measurement_fields(m) -> dict:
    """The fields of a ``measurement`` event for an ``ObjectMeasurement`` (SI; null where not measured)."""
    out = {"code": int(m.code), "reason": m.reason}
    out.update({k: float(getattr(m, k)) for k in MEASUREMENT_KEYS})
    out["round"] = bool(m.round)
    return out


def placement_fields(p) -> dict:
    """The fields of a ``plan`` event for a ``Placement`` (SI; null where not placed)."""
    out = {"planner": p.planner, "ok": bool(p), "reason": p.reason}
    out.update({k: float(getattr(p, k)) for k in PLACEMENT_KEYS})
    out["decision_s"] = float(p.decision_s)
    out["knowledge"], out["rollouts"] = p.knowledge, int(p.rollouts)  # what the planner was told, how far it looked
    return out


def check_fields(obs) -> dict:
    """The fields of a ``placement_checked`` event for a ``PlacementObservation`` (SI; null where not seen)."""
    out = {"found": bool(obs.found), "ok": bool(obs.ok), "reason": obs.reason}
    out.update({k: float(getattr(obs, k)) for k in CHECK_KEYS})
    return out


def jsonable(value: Any) -> Any:
    """JSON-safe copy of an event's fields: NaN/inf -> null, numpy scalars and arrays -> Python numbers and lists."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    if isinstance(value, Path):
        return str(value)
    raise ValueError(f"journal: cannot record a value of type {type(value).__name__} ({value!r})")
