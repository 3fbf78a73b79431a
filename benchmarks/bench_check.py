"""Placement-check benchmark: does the check find the operator's real mistakes, and only those?

Containers of random catalog goods (600 x 400 x 300 mm crate, margin 5 mm, the ``smart`` planner) are
packed on rendered sensing (every height map built from a simulated D435 frame of the container)
by a simulated operator who places each item within +-3 mm / +-3 deg of the proposal and, for a
share of the items, makes a gross error (``SimulatedOperator.gross_error_share``: put 20-80 mm off,
turned 90 degrees, put in another spot, not put in). Every placement is checked
(``smartpack.placement_check``) on the height map the plan was made on and the next one; a
placement that came to rest above H_max closes the container, and the crate with it is rendered
once more for its check.

Truth comes from the simulated world: a placement is a gross error when the box is missing, its
centre is 20 mm or more from the proposal, or (a footprint that is not square) it is turned 45
degrees or more; it is a small one when the operator made no gross error. A gross error the walls
pushed back to within 20 mm is neither and is counted apart. Reported: the share of gross errors
found (``ok`` false), false alarms among the small ones, and the pose error (observed against true
footprint centre and yaw) of every item found.

    nice -n 10 .venv/bin/python benchmarks/bench_check.py --containers 24 --seed 2026 --out bench_check.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.stats import binomtest

from smartpack.cli import run_script
from smartpack.domain import Item
from smartpack.heightmap import build_heightmap
from smartpack.items import catalog_goods, catalog_stream
from smartpack.placement_check import SQUARE_M, PlacementCheck, check_placement, imager_positions, wrap_angle
from smartpack.planning.knowledge import Knowledge
from smartpack.sim.d435 import SimulatedD435
from smartpack.sim.packing import pack_container, station_for
from smartpack.sim.world import OperatorAction, SimulatedOperator, World
from smartpack.station import StationConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_plan import cpu_model  # noqa: E402 - the planning benchmark's machine line

GROSS_OFFSET_M = 0.020  # the smallest "put off" of issue 18
GROSS_YAW_RAD = math.radians(45.0)  # a turn nearer 90 than 0 degrees


class LoggingOperator:
    """A ``SimulatedOperator`` that keeps what it did with each item, for the truth."""

    def __init__(self, operator: SimulatedOperator):
        self.operator = operator
        self.actions: list[OperatorAction] = []

    def place(self, world, sx_m, sy_m, sz_m, x_m, y_m, yaw_rad, rng, name=""):
        action = self.operator.act(world, sx_m, sy_m, sz_m, x_m, y_m, yaw_rad, rng, name)
        self.actions.append(action)
        return action.box


def rate(hits: int, n: int) -> dict:
    """A share with its 95% Clopper-Pearson interval."""
    if n == 0:
        return {"rate": math.nan, "ci95": [math.nan, math.nan]}
    ci = binomtest(hits, n).proportion_ci(0.95)
    return {"rate": hits / n, "ci95": [ci.low, ci.high]}


def percentile(values, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else math.nan


def run(containers: int, seed: int, share: float, check: PlacementCheck, progress: bool) -> dict:
    cv2.setNumThreads(1)
    config = station_for(StationConfig(), (0.6, 0.4, 0.3), margin_m=0.005)
    size = config.container.inner_size_m
    goods = Knowledge.assortment(catalog_goods(size))  # what smart looks ahead with, as in bench_plan
    imagers = imager_positions(config.container_camera.T, config.container_camera.baseline_m)
    rows = []
    rendered_after = 0
    cc = config.container_camera
    camera = SimulatedD435(cc.intrinsics.to_intrinsics(), cc.T, serial="SIMCONTAINER", rng=seed)
    t_check: list[float] = []
    for c, ss in enumerate(np.random.SeedSequence(seed).spawn(containers)):
        items_ss, run_ss = ss.spawn(2)
        operator = LoggingOperator(SimulatedOperator(0.003, math.radians(3.0), gross_error_share=share))
        maps: list = []
        result = pack_container(
            catalog_stream(np.random.default_rng(items_ss), size), config, "smart", operator=operator,
            sensing="rendered", knowledge=goods, rng=np.random.default_rng(run_ss), seq=str(c),
            on_heightmap=lambda hm, p, maps=maps: maps.append((hm, p)),
        )
        for k, action in enumerate(operator.actions):
            (before, p) = maps[k]
            if k + 1 < len(maps):
                after = maps[k + 1][0]
            else:  # it came to rest above H_max and closed the container: render the crate with it
                after = build_heightmap(camera.render(World(size, [*result.boxes, action.box]).shapes()), config)
                rendered_after += 1
            t0 = time.perf_counter()
            obs = check_placement(before, after, Item(p.w_m, p.h_m, p.d_m), p, check, imagers)
            t_check.append(time.perf_counter() - t0)
            square = abs(p.w_m - p.h_m) < SQUARE_M
            period = math.pi / 2 if square else math.pi
            b = action.box
            row = {"container": c, "step": k, "mistake": action.mistake, "found": obs.found, "ok": obs.ok,
                   "reason": obs.reason, "size_mm": [round(1e3 * v) for v in (p.w_m, p.h_m, p.d_m)]}
            if b is None:
                row["truth"] = "gross"
            else:
                true_offset = math.hypot(b.x_m - p.x_m, b.y_m - p.y_m)
                true_yaw = abs(wrap_angle(b.yaw_rad - p.yaw_rad, period))
                gross = true_offset >= GROSS_OFFSET_M or (not square and true_yaw >= GROSS_YAW_RAD)
                row["truth"] = "gross" if gross else ("small" if not action.mistake else "between")
                row["true_offset_mm"] = round(1e3 * true_offset, 2)
                if obs.found:
                    row["pose_error_mm"] = 1e3 * math.hypot(obs.x_m - b.x_m, obs.y_m - b.y_m)
                    row["yaw_error_deg"] = abs(math.degrees(wrap_angle(obs.yaw_rad - b.yaw_rad, period)))
                    row["top_error_mm"] = 1e3 * (obs.top_m - b.z_top_m)
            rows.append(row)
        if progress:
            print(f"bench_check: container {c + 1}/{containers}: {len(operator.actions)} placements, "
                  f"{sum(a.mistake != '' for a in operator.actions)} gross; closed: {result.closed_reason}",
                  file=sys.stderr, flush=True)
    gross = [r for r in rows if r["truth"] == "gross"]
    small = [r for r in rows if r["truth"] == "small"]
    found = [r for r in rows if "pose_error_mm" in r]
    pose = [r["pose_error_mm"] for r in found]
    yaw = [r["yaw_error_deg"] for r in found]
    by_kind = {}
    for r in gross:
        k = by_kind.setdefault(r["mistake"] or "(small, but truly gross)", [0, 0])
        k[0] += 1
        k[1] += not r["ok"]
    return {
        "machine": {"cpu": cpu_model(), "cores": os.cpu_count(),
                    "python": platform.python_version()},
        "settings": {"containers": containers, "seed": seed, "gross_error_share": share,
                     "tolerances": {"offset_mm": 1e3 * check.offset_m, "yaw_deg": math.degrees(check.yaw_rad),
                                    "top_mm": 1e3 * check.top_m}},
        "placements": len(rows),
        "closing_placements": rendered_after,
        "gross": len(gross),
        "gross_found": sum(not r["ok"] for r in gross),
        "detection_rate": rate(sum(not r["ok"] for r in gross), len(gross)),
        "detection_by_kind": {k: {"n": n, "found": f} for k, (n, f) in by_kind.items()},
        "small": len(small),
        "false_alarms": sum(not r["ok"] for r in small),
        "false_alarm_rate": rate(sum(not r["ok"] for r in small), len(small)),
        "between": sum(r["truth"] == "between" for r in rows),
        "pose_error_mm": {"median": percentile(pose, 50), "p95": percentile(pose, 95),
                          "max": max(pose, default=math.nan)},
        "yaw_error_deg": {"median": percentile(yaw, 50), "p95": percentile(yaw, 95), "max": max(yaw, default=math.nan)},
        "check_ms": {"median": 1e3 * percentile(t_check, 50), "max": 1e3 * max(t_check, default=math.nan)},
        "missed": [r for r in gross if r["ok"]],
        "false_alarm_rows": [r for r in small if not r["ok"]],
        "worst_pose": sorted(found, key=lambda r: -r["pose_error_mm"])[:5],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--containers", type=int, default=12)
    ap.add_argument("--seed", type=int, default=18)
    ap.add_argument("--gross-error-share", type=float, default=0.3)
    ap.add_argument("--out", default=None, help="write the JSON here too")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    t0 = time.process_time()
    out = run(args.containers, args.seed, args.gross_error_share, PlacementCheck(), not args.quiet)
    out["cpu_s"] = round(time.process_time() - t0, 1)
    text = json.dumps(out, indent=1)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
