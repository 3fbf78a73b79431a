"""``smartpack bench measure``: the paper's Table 1 reproduced on the D435 simulator.

Six beverage kinds x N frames each, every frame a new random yaw and pick offset; both
measurement variants run on the same frames, pinned to one CPU core.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import cv2
import numpy as np

from smartpack.measure import measure_object, measure_object_paper
from smartpack.sim.d435 import SimulatedD435
from smartpack.sim.picker import BEVERAGES, picker_station_shapes, random_held_object
from smartpack.station import load_config

# The paper's Table 1 (Sensors 2020, 20(16), 4448): min, max, mean, std.
PAPER_TABLE_1 = {
    "time_ms": (20.6, 35.4, 27.6, 4.4),
    "w_mm": (2.6, 7.6, 5.0, 1.4),
    "h_mm": (1.8, 7.7, 5.1, 1.6),
    "d_mm": (0.1, 4.8, 2.4, 1.4),
    "phi_deg": (0.0, 5.9, 3.2, 1.9),
    "px_mm": (0.6, 7.5, 4.3, 2.3),
    "py_mm": (0.7, 7.4, 4.1, 2.1),
}
COLUMNS = list(PAPER_TABLE_1)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks on the simulator")
    bench_sub = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    m = bench_sub.add_parser("measure", help="Table 1: measurement error and time, paper vs station variant")
    m.add_argument("--frames", type=int, default=20, help="frames per object kind (paper: 20)")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--max-offset-mm", type=float, default=30.0, help="pick offset from the object centre")
    m.add_argument("--max-tilt-deg", type=float, default=0.0, help="swing of the held object")
    m.add_argument("--config", default=None, help="station.toml")
    m.add_argument("--json", action="store_true", help="print the results as one JSON object")
    m.set_defaults(handler=run_measure)


def _errors(m, truth: dict, round_shape: bool) -> dict:
    return {
        "w_mm": abs(m.w_m - truth["w_m"]) * 1000,
        "h_mm": abs(m.h_m - truth["h_m"]) * 1000,
        "d_mm": abs(m.d_m - truth["d_m"]) * 1000,
        # A round footprint has no orientation to measure.
        "phi_deg": math.nan if round_shape else abs(math.degrees(m.phi_rad - truth["phi_rad"])),
        "px_mm": abs(m.px_m - truth["px_m"]) * 1000,
        "py_mm": abs(m.py_m - truth["py_m"]) * 1000,
    }


def _stats(values: list[float]) -> tuple[float, float, float, float]:
    a = np.array([v for v in values if not math.isnan(v)])
    return (float(a.min()), float(a.max()), float(a.mean()), float(a.std())) if a.size else (math.nan,) * 4


def run_measure(args: argparse.Namespace) -> int:
    if args.frames < 1:
        raise ValueError(f"--frames must be at least 1, got {args.frames}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    config = load_config(args.config)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # "on one core"
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    camera = SimulatedD435(config.picker_camera.intrinsics.to_intrinsics(), np.eye(4), rng=rng)
    variants = {"paper_faithful": measure_object_paper, "station": measure_object}
    rows = {name: {c: [] for c in COLUMNS} for name in variants}
    failures = {name: 0 for name in variants}
    per_kind = {name: {} for name in variants}
    total = len(BEVERAGES) * args.frames
    done = 0
    for kind in BEVERAGES:
        for _ in range(args.frames):
            obj = random_held_object(kind, rng, args.max_offset_mm / 1000, math.radians(args.max_tilt_deg))
            frame = camera.render(picker_station_shapes(obj, config.picker.z_picker_m))
            for name, measure in variants.items():
                measure(frame, config)  # warm caches so the timing is of the measurement alone
                t0 = time.perf_counter()
                m = measure(frame, config)
                dt_ms = (time.perf_counter() - t0) * 1000
                if not m:
                    failures[name] += 1
                    continue
                errs = _errors(m, obj.truth(m.phi_rad), obj.shape == "cylinder")
                errs["time_ms"] = dt_ms
                for c in COLUMNS:
                    rows[name][c].append(errs[c])
                per_kind[name].setdefault(kind, []).append(errs)
            done += 1
            print(f"\rbench measure: {done}/{total} frames", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    result = {
        "frames": total,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, one core used",
        "paper_table_1": {c: dict(zip(("min", "max", "mean", "std"), v)) for c, v in PAPER_TABLE_1.items()},
        "failures": failures,
    }
    for name in variants:
        result[name] = {c: dict(zip(("min", "max", "mean", "std"), _stats(rows[name][c]))) for c in COLUMNS}
        result[name]["time_ms"]["median"] = float(np.median(rows[name]["time_ms"]))
        result[name]["per_kind_mean"] = {
            kind: {c: float(np.nanmean([e[c] for e in errs])) if c != "phi_deg" or not all(
                math.isnan(e[c]) for e in errs) else None for c in COLUMNS}
            for kind, errs in per_kind[name].items()
        }
    if args.json:
        json.dump(result, sys.stdout, indent=1)
        print()
        return 0
    print(format_table(result))
    return 0


def format_table(result: dict) -> str:
    """Markdown table: the paper's Table 1 beside both variants run on the same frames."""
    labels = {
        "paper_table_1": "paper's Table 1 (real D435)",
        "paper_faithful": "paper-faithful Algorithm 1 (simulator)",
        "station": "station measurement (simulator)",
    }
    lines = [
        "| source | stat | " + " | ".join(COLUMNS) + " |",
        "|---|---|" + "---:|" * len(COLUMNS),
    ]
    for name, label in labels.items():
        stats = result[name]
        for stat in ("min", "max", "mean", "std"):
            cells = " | ".join(f"{stats[c][stat]:.2f}" for c in COLUMNS)
            lines.append(f"| {label} | {stat} | {cells} |")
        if "median" in stats["time_ms"]:
            lines.append(f"| {label} | median | {stats['time_ms']['median']:.2f} |" + " |" * (len(COLUMNS) - 1))
    lines.append("")
    lines.append(f"Frames: {result['frames']}; failures: {result['failures']}; machine: {result['machine']}.")
    return "\n".join(lines)
