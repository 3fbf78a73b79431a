"""A recorded session summarised for export: items, placements, occupancy over time and timings.

Read from the journal alone (docs/recordings.md), so a session killed mid-way is summarised up to
its last complete line. Millimetres and degrees here: this is an edge of the library (CSV/JSON for
people and spreadsheets).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from smartpack.recording import read_journal, session_end

CSV_COLUMNS = (
    "step", "container", "name", "code", "w_mm", "h_mm", "d_mm", "phi_deg", "planner", "ok", "x_mm", "y_mm",
    "yaw_deg", "h_thres_mm", "cost", "measure_ms", "decision_ms", "outcome", "occupancy_after",
)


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


def session_summary(session: str | Path, journal: tuple[list[dict], list[str]] | None = None) -> dict:
    """The session's items (one per item presented and planned), placements, containers and timings.

    ``journal``: ``read_journal`` of the session's journal, when the caller has read it already.
    """
    session = Path(session)
    records, warnings = journal if journal is not None else read_journal(session / "journal.jsonl")
    t0 = records[0]["t"] if records else 0.0
    start = next((r for r in records if r["event"] == "session_start"), {})
    items: list[dict] = []
    placed: list[dict] = []  # the items in the current container, in order
    containers: list[dict] = []
    occupancy: list[dict] = []
    container, name, current = 1, "", None
    measure_s, decision_s, confirm_t = [], [], []
    for r in records:
        ev = r["event"]
        if ev == "item_presented":
            name, current = r.get("name") or "", None
        elif ev == "measurement":
            if r.get("time_s") is not None:
                measure_s.append(r["time_s"])
            current = {
                "step": r.get("step"), "container": container, "name": name, "code": r.get("code"),
                "w_mm": _mm(r.get("w_m")), "h_mm": _mm(r.get("h_m")), "d_mm": _mm(r.get("d_m")),
                "phi_deg": _deg(r.get("phi_rad")), "measure_ms": _mm(r.get("time_s")),
                "planner": None, "ok": None, "x_mm": None, "y_mm": None, "yaw_deg": None, "h_thres_mm": None,
                "cost": None, "decision_ms": None, "outcome": "measurement failed" if r.get("code") else "",
                "occupancy_after": None, "seq": r["seq"],
            }
            items.append(current)
        elif ev == "plan" and current is not None:
            decision_s.append(r.get("decision_s") or 0.0)
            current.update({
                "planner": r.get("planner"), "ok": r.get("ok"), "x_mm": _mm(r.get("x_m")), "y_mm": _mm(r.get("y_m")),
                "yaw_deg": _deg(r.get("yaw_rad")), "h_thres_mm": _mm(r.get("h_thres_m")), "cost": r.get("cost"),
                "decision_ms": _mm(r.get("decision_s")),
                "outcome": "proposed" if r.get("ok") else f"no placement: {r.get('reason', '')}",
            })
            current["_plan"] = r
        elif ev == "confirm" and current is not None and current.get("_plan"):
            p = current["_plan"]
            current["outcome"] = "placed"
            confirm_t.append(r["t"])
            placed.append({
                "step": r.get("step"), "container": container, "name": r.get("name") or current["name"],
                "w_m": p["w_m"], "h_m": p["h_m"], "d_m": p["d_m"], "x_m": p["x_m"], "y_m": p["y_m"],
                "z_bottom_m": p["h_thres_m"], "yaw_rad": p["yaw_rad"],
            })
        elif ev == "skip" and current is not None:
            current["outcome"] = "skipped"
        elif ev == "undo":
            for it in reversed(items):
                if it["step"] == r.get("step") and it["outcome"] == "placed":
                    it["outcome"] = "undone"
                    break
            placed = [b for b in placed if b["step"] != r.get("step")]
        elif ev == "new_container":
            containers.append({"container": container, "occupancy": r.get("occupancy"), "items": r.get("items"),
                               "boxes": placed})
            container, placed = container + 1, []
        elif ev == "container_capture":
            occupancy.append({"seq": r["seq"], "t_s": round(r["t"] - t0, 3), "step": r.get("step"),
                              "container": r.get("container", container), "occupancy": r.get("occupancy")})
            if current is not None and current["outcome"] == "placed" and current["occupancy_after"] is None:
                current["occupancy_after"] = r.get("occupancy")
    containers.append({"container": container, "occupancy": occupancy[-1]["occupancy"] if occupancy else 0.0,
                       "items": len(placed), "boxes": placed})
    for it in items:
        it.pop("_plan", None)
    steps_s = list(np.diff(confirm_t)) if len(confirm_t) > 1 else []
    frames = {}
    for cam in ("picker", "container"):
        f = session / f"{cam}.db3"
        frames[cam] = {"bytes": f.stat().st_size if f.exists() else 0}
    end = next((r for r in reversed(records) if r["event"] == "session_end"), None)
    if end is not None:
        for cam, n in (end.get("frames") or {}).items():
            frames.setdefault(cam, {})["frames"] = n
    ended_cleanly, end_error = session_end(records)
    return {
        "session": session.name,
        "source": start.get("source"),
        "planner": start.get("planner"),
        "events": len(records),
        "ended_cleanly": ended_cleanly,
        "end_error": end_error,
        "duration_s": round(records[-1]["t"] - t0, 3) if records else 0.0,
        "warnings": warnings,
        "items": items,
        "containers": containers,
        "occupancy": occupancy,
        "timings": {"measurement": _stats_ms(measure_s), "decision": _stats_ms(decision_s),
                    "step": _stats_ms(steps_s)},
        "recordings": frames,
        "errors": [{"seq": r["seq"], "camera": r.get("camera"), "message": r.get("message")}
                   for r in records if r["event"] == "error"],
    }


def summary_csv(summary: dict) -> str:
    """One CSV row per measured item (``CSV_COLUMNS``)."""
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=CSV_COLUMNS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for it in summary["items"]:
        w.writerow({k: "" if it.get(k) is None else it[k] for k in CSV_COLUMNS})
    return out.getvalue()
