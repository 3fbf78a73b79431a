"""A recorded session summarised for export: items, placements, occupancy over time and timings.

Read from the journal alone, through its fold (docs/recordings.md), so a session killed mid-way is
summarised up to its last complete line. Millimetres and degrees here: this is an edge of the library (CSV/JSON for
people and spreadsheets).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from smartpack.domain import PlacedItem
from smartpack.journal.fold import Attempt, fold
from smartpack.orders import OrderProgress
from smartpack.recording import read_journal

CSV_COLUMNS = (
    "step", "container", "name", "code", "w_mm", "h_mm", "d_mm", "phi_deg", "planner", "ok", "x_mm", "y_mm",
    "yaw_deg", "h_thres_mm", "cost", "measure_ms", "decision_ms", "outcome", "occupancy_after",
    "order", "shelf_slot",
    "check", "seen_x_mm", "seen_y_mm", "seen_yaw_deg", "seen_top_mm", "offset_mm", "yaw_error_deg", "accepted",
)
CHECK_COLUMNS = CSV_COLUMNS[CSV_COLUMNS.index("check"):]
"""The placement check beside the plan: its sentence ("placed as proposed", "placed 34 mm to the left, ..."),
the pose seen (container frame, mm, degrees; empty when not found or not checked), and whether the operator
accepted it as placed (that pose is then the item's placement)."""


def _mm(v) -> float | None:
    return None if v is None else round(float(v) * 1000.0, 2)


def _deg(v) -> float | None:
    return None if v is None else round(math.degrees(float(v)), 3)


def _stats_ms(values_s: list[float]) -> dict:
    if not values_s:
        return {"n": 0, "median_ms": None, "mean_ms": None, "max_ms": None}
    a = np.asarray(values_s, dtype=np.float64) * 1000.0
    return {"n": len(a), "median_ms": round(float(np.median(a)), 3), "mean_ms": round(float(a.mean()), 3),
            "max_ms": round(float(a.max()), 3)}


def _num(v: float | None) -> float | None:
    """A journal value as JSON holds it: NaN (not recorded) -> None."""
    return None if v is None or math.isnan(v) else v


def _row(a: Attempt, orders: dict[int, int]) -> dict:
    """An attempt as the summary's ``items`` row (mm, degrees, ms); ``orders``: container -> its order."""
    m, p = a.measurement, a.plan
    row = {
        "order": orders.get(a.container), "shelf_slot": None if a.shelf_slot is None else a.shelf_slot + 1,
        "step": a.step, "container": a.container, "name": a.name, "code": m.code,
        "w_mm": _mm(_num(m.w_m)), "h_mm": _mm(_num(m.h_m)), "d_mm": _mm(_num(m.d_m)),
        "phi_deg": _deg(_num(m.phi_rad)), "measure_ms": _mm(a.measure_s),
        "planner": None, "ok": None, "x_mm": None, "y_mm": None, "yaw_deg": None, "h_thres_mm": None,
        "cost": None, "decision_ms": None, "outcome": a.outcome, "occupancy_after": a.occupancy_after, "seq": a.seq,
        **dict.fromkeys(CHECK_COLUMNS),
    }
    if p is not None:
        row.update({
            "planner": p.planner or None, "ok": bool(p), "x_mm": _mm(_num(p.x_m)), "y_mm": _mm(_num(p.y_m)),
            "yaw_deg": _deg(_num(p.yaw_rad)), "h_thres_mm": _mm(_num(p.h_thres_m)), "cost": _num(p.cost),
            "decision_ms": _mm(_num(p.decision_s)),
        })
    c = a.check
    if c is not None:
        row.update({
            "check": c.reason or ("placed as proposed" if c else "not as proposed"), "seen_x_mm": _mm(_num(c.x_m)),
            "seen_y_mm": _mm(_num(c.y_m)), "seen_yaw_deg": _deg(_num(c.yaw_rad)), "seen_top_mm": _mm(_num(c.top_m)),
            "offset_mm": _mm(_num(c.offset_m)), "yaw_error_deg": _deg(_num(c.yaw_error_rad)), "accepted": a.accepted,
        })
    return row


def _box(container: int, b: PlacedItem) -> dict:
    return {"step": b.step, "container": container, "name": b.name, "w_m": b.w_m, "h_m": b.h_m, "d_m": b.d_m,
            "x_m": b.x_m, "y_m": b.y_m, "z_bottom_m": b.z_bottom_m, "yaw_rad": b.yaw_rad}


def _order(number: int, p: OrderProgress, first_container: int) -> dict:
    """An order as the summary's ``orders`` entry (``OrderProgress``: its crates, items and shelf moves)."""
    return {"order": number, "name": p.order, "known": p.known is not None,
            "goods": None if p.known is None else len(p.known), "items_arrived": p.items_arrived,
            "items_placed": p.items_placed, "skipped": p.skipped, "short": [g.name for g in p.short],
            "crates": p.crates_used,
            "crate_items": list(p.crate_items), "shelf_moves": p.shelf_moves, "on_shelf": len(p.on_shelf()),
            "complete": p.is_closed, "first_container": first_container}


def _orders(s) -> tuple[list[dict], dict[int, int]]:
    """The session's orders (the completed ones, then the open one) and each container's order."""
    by_container = {c.container: c.order for c in s.closed}
    by_container[s.container] = s.order.number
    out = [_order(k, p, min((c.container for c in s.closed if c.order == k), default=s.order.first_container))
           for k, p in enumerate(s.order.done, start=1)]
    out.append(_order(s.order.number, s.order.progress, s.order.first_container))
    return out, by_container


def session_summary(session: str | Path, journal: tuple[list[dict], list[str]] | None = None) -> dict:
    """The session's items (one per measurement), placements, containers and timings: the journal's
    fold (``smartpack.journal.fold``) in the export's words.

    ``journal``: ``read_journal`` of the session's journal, when the caller has read it already.
    """
    session = Path(session)
    records, warnings = journal if journal is not None else read_journal(session / "journal.jsonl")
    s = fold(records)
    t0 = s.t_first or 0.0
    occupancy = [{"seq": c.seq, "t_s": round(c.t - t0, 3), "step": c.step, "container": c.container,
                  "occupancy": c.occupancy} for c in s.captures]
    orders, order_of = _orders(s)
    containers = [{"container": c.container, "order": c.order, "occupancy": c.occupancy, "items": c.items,
                   "boxes": [_box(c.container, b) for b in c.placed]} for c in s.closed]
    containers.append({"container": s.container, "order": s.order.number,
                       "occupancy": occupancy[-1]["occupancy"] if occupancy else 0.0,
                       "items": len(s.placed), "boxes": [_box(s.container, b) for b in s.placed]})
    planned = [a.plan for a in s.attempts if a.plan is not None]
    confirm_t = [a.placed_t for a in s.attempts if a.placed_t is not None]
    frames = {}
    for cam in ("picker", "container"):
        f = session / f"{cam}.db3"
        frames[cam] = {"bytes": f.stat().st_size if f.exists() else 0}
    for cam, n in s.end.frames if s.end is not None else ():
        frames.setdefault(cam, {})["frames"] = n
    return {
        "session": session.name,
        "source": s.source or None,
        "planner": s.planner or None,
        "events": len(records),
        "ended_cleanly": s.ended_cleanly,
        "end_error": s.end_error,
        "duration_s": round((s.t_last or t0) - t0, 3),
        "warnings": warnings,
        "items": [_row(a, order_of) for a in s.attempts],
        "orders": orders,
        "containers": containers,
        "occupancy": occupancy,
        "timings": {"measurement": _stats_ms([a.measure_s for a in s.attempts if a.measure_s is not None]),
                    "decision": _stats_ms([_num(p.decision_s) or 0.0 for p in planned]),
                    "step": _stats_ms(list(np.diff(confirm_t)) if len(confirm_t) > 1 else [])},
        "recordings": frames,
        "errors": [{"seq": f.seq, "camera": f.camera, "message": f.message} for f in s.faults],
    }


def summary_csv(summary: dict) -> str:
    """One CSV row per measured item (``CSV_COLUMNS``)."""
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for it in summary["items"]:
        w.writerow({k: "" if it.get(k) is None else it[k] for k in CSV_COLUMNS})
    return out.getvalue()
