"""``smartpack measure RECORDING --json``: Algorithm 1 on every depth frame of a picker recording."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from smartpack.measure import ObjectMeasurement, fuse_measurements, measure_object, measure_object_paper
from smartpack.replay import recorded_role
from smartpack.sources.playback import read_depth_frames
from smartpack.sources.player import recorded_frame_count
from smartpack.station import load_config

VARIANTS = {"station": measure_object, "paper": measure_object_paper}
SAME_OBJECT_SPREAD_M = 0.010  # frames of one held object agree within a few mm (docs/benchmarks.md, Table 1)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("measure", help="measure the held object in every frame of a picker recording")
    p.add_argument("recording", type=Path, help="RealSense recording (.db3 or .bag) of the picker camera")
    p.add_argument("--config", type=Path, default=None, help="station.toml (default: the built-in station)")
    p.add_argument("--json", action="store_true", help="print one JSON object (docs/architecture.md contract)")
    p.add_argument(
        "--variant", choices=sorted(VARIANTS), default="station",
        help="station: metric sub-pixel fit (default); paper: Algorithm 1 as published",
    )
    p.set_defaults(handler=run)


def _mm(value_m: float) -> float | None:
    return None if math.isnan(value_m) else round(value_m * 1000.0, 2)


def frame_record(index: int, m: ObjectMeasurement, time_ms: float) -> dict:
    """One entry of the ``frames`` list; every key but frame/code/time_ms is null on an error."""
    ok = bool(m)
    return {
        "frame": index,
        "code": m.code,
        "w_mm": _mm(m.w_m) if ok else None,
        "h_mm": _mm(m.h_m) if ok else None,
        "d_mm": _mm(m.d_m) if ok else None,
        "phi_deg": round(math.degrees(m.phi_rad), 3) if ok else None,
        "px_mm": _mm(m.px_m) if ok else None,
        "py_mm": _mm(m.py_m) if ok else None,
        "center_x_mm": _mm(m.center_x_m) if ok else None,
        "center_y_mm": _mm(m.center_y_m) if ok else None,
        "time_ms": round(time_ms, 3),
    }


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    measure = VARIANTS[args.variant]
    records, good, reasons = [], [], {}
    frames = read_depth_frames(args.recording)
    for index, frame in enumerate(frames):
        if index == 0 and recorded_role(frame, config) == "container":  # it "measured" the crate as an object
            for _ in frames:  # read to the end: the teardown that never crashed (recordings.md)
                pass
            raise ValueError(f"{args.recording}: holds the container camera's frames (serial {frame.serial}); "
                             "measure reads a picker camera's recording")
        t0 = time.perf_counter()
        m = measure(frame, config)
        records.append(frame_record(index, m, (time.perf_counter() - t0) * 1000.0))
        if m:
            good.append(m)
        else:
            reasons.setdefault(str(m.code), m.reason)
    if not records:
        raise ValueError(f"{args.recording}: the recording holds no depth frame")
    recorded = recorded_frame_count(args.recording)
    if recorded is not None and len(records) < recorded:  # the player ends at the first frame it cannot decode
        print(f"smartpack measure: warning: {args.recording}: read {len(records)} of its {recorded} recorded depth "
              "frames; the rest could not be decoded (the file is damaged there)", file=sys.stderr)
    times = np.array([r["time_ms"] for r in records])
    summary = {
        "recording": str(args.recording),
        "variant": args.variant,
        "frames": len(records),
        "measured": len(good),
        "errors": {code: sum(r["code"] == int(code) for r in records) for code in reasons},
        "error_reasons": reasons,
        "time_ms_median": round(float(np.median(times)), 3),
        "time_ms_max": round(float(times.max()), 3),
        "fused": frame_record(-1, fuse_measurements(good), 0.0) if good else None,
    }
    if summary["fused"]:
        del summary["fused"]["frame"], summary["fused"]["time_ms"]
        sizes_m = np.array([(m.w_m, m.h_m, m.d_m) for m in good])
        spread_m = float((sizes_m.max(axis=0) - sizes_m.min(axis=0)).max())
        if spread_m > SAME_OBJECT_SPREAD_M:  # a session's picker.db3 holds every item of the session
            print(f"smartpack measure: warning: the frames' sizes differ by up to {spread_m * 1e3:.0f} mm (several "
                  "objects?): the fused measurement is a median over all of them", file=sys.stderr)
    if args.json:
        json.dump({"frames": records, "summary": summary}, sys.stdout)
        sys.stdout.write("\n")
        return 0
    header = ("w_mm", "h_mm", "d_mm", "phi_deg", "px_mm", "py_mm")
    print(f"{'frame':>5} {'code':>4} " + " ".join(f"{k:>7}" for k in header) + f" {'ms':>6}")
    for r in records:
        cells = [r[k] for k in header]
        shown = " ".join(f"{'-' if c is None else c:>7}" for c in cells)
        print(f"{r['frame']:>5} {r['code']:>4} {shown} {r['time_ms']:>6.2f}")
    print(f"{len(good)} of {len(records)} frames measured; median {summary['time_ms_median']} ms per frame")
    for code, reason in reasons.items():
        print(f"code {code}: {reason} ({summary['errors'][code]} frames)")
    return 0
