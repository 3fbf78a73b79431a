"""Planners on real grocery orders: the five BED-BPP orders vendored in ``benchmarks/data/bed-bpp/``.

BED-BPP (Kagerer et al., IJRR 2023, MIT licence) records real chilled and frozen grocery orders:
each an arrival sequence of cases (sizes in mm) bound for a euro pallet (1200 x 800 mm) or a roll
container (800 x 700 mm), stacked to at most 2000 mm (the benchmark's limits). Each order is packed
once per planner, in its recorded arrival order, with the catalog workload's margin (5 mm) and
placement error (+-3 mm / +-3 deg) and the exact height map (a pallet is not under the station's
container camera). ``smart`` is told the rest of the order (``pack_container(knowledge="order")``,
as ``smartpack simulate --items`` does); ``smart:blind`` is not. As everywhere in this project,
the first case without a feasible placement closes the target, and the measure is how much of the
order a planner gets onto it.

    .venv/bin/python benchmarks/bench_orders.py --out benchmarks/results/bench_orders.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from smartpack.cli import run_script
from smartpack.domain import Item
from smartpack.planning import PLANNERS
from smartpack.planning.knowledge import Knowledge
from smartpack.sim.packing import pack_container, station_for
from smartpack.sim.world import SimulatedOperator
from smartpack.station import StationConfig

ORDERS_JSON = Path(__file__).resolve().parent / "data" / "bed-bpp" / "5_bed-bpp.json"
TARGETS_M = {"euro-pallet": (1.2, 0.8, 2.0), "rollcontainer": (0.8, 0.7, 2.0)}  # BED-BPP's bases, 2000 mm high


def load_orders(path: Path = ORDERS_JSON, rng: np.random.Generator | int = 0) -> list[dict]:
    """Every order as {"order", "target", "size_m", "items"}: items in arrival order, each as the picker
    holds it (length x width footprint, height up) with a random measured phi (the paper's virtual objects)."""
    rng = np.random.default_rng(rng)
    orders = []
    for key, order in json.loads(Path(path).read_text()).items():
        target = order["properties"]["target"]
        cases = sorted(order["item_sequence"].values(), key=lambda c: int(c["sequence"]))
        items = [Item(c["length/mm"] / 1e3, c["width/mm"] / 1e3, c["height/mm"] / 1e3,
                      float(rng.uniform(-math.pi / 2, math.pi / 2)), c["article"]) for c in cases]
        orders.append({"order": key, "target": target, "size_m": TARGETS_M[target], "items": items})
    return orders


def run(planners: list[str], resolution_m: float, seed: int, progress: bool, path: Path = ORDERS_JSON) -> dict:
    cv2.setNumThreads(1)
    orders = load_orders(path, rng=seed)
    out = {"machine_python": sys.version.split()[0], "seed": seed, "resolution_mm": resolution_m * 1e3,
           "margin_mm": 5.0, "error_mm": 3.0, "error_deg": 3.0, "orders": []}
    for order in orders:
        size = order["size_m"]
        config = station_for(StationConfig(), size, margin_m=0.005)
        config = dataclasses.replace(config, planning=dataclasses.replace(config.planning, resolution_m=resolution_m))
        volume = sum(i.w_m * i.h_m * i.d_m for i in order["items"])
        row = {"order": order["order"], "target": order["target"], "items": len(order["items"]),
               "order_share": volume / (size[0] * size[1] * size[2]), "planners": {}}
        for spec in planners:
            planner, _, variant = spec.partition(":")
            t0 = time.perf_counter()
            r = pack_container(order["items"], config, planner, operator=SimulatedOperator(0.003, math.radians(3.0)),
                               sensing="ideal", rng=np.random.default_rng([seed, int(order["order"])]),
                               seq=order["order"], knowledge="order" if variant != "blind" else Knowledge())
            placed_volume = r.occupancy * size[0] * size[1] * size[2]
            row["planners"][spec] = {
                "items_placed": r.items_placed, "share_of_order_volume": placed_volume / volume,
                "occupancy": r.occupancy, "closed": r.closed_reason,
                "decision_ms_median": float(np.median(r.decision_s) * 1e3), "would_tip": r.unstable,
                "wall_s": time.perf_counter() - t0,
            }
            if progress:
                print(f"bench_orders: {order['order']} ({order['target']}) {spec}: {r.items_placed}/"
                      f"{len(order['items'])} cases, {r.closed_reason}", file=sys.stderr, flush=True)
        out["orders"].append(row)
    return out


def markdown(results: dict) -> str:
    planners = list(results["orders"][0]["planners"])
    lines = ["| order | target | cases | order volume / target volume | "
             + " | ".join(f"{p}: cases placed (volume)" for p in planners) + " |",
             "|---|---|---|---|" + "---|" * len(planners)]
    for row in results["orders"]:
        cells = [f"{r['items_placed']}/{row['items']} ({100 * r['share_of_order_volume']:.0f}%)"
                 for r in row["planners"].values()]
        lines.append(f"| {row['order']} | {row['target']} | {row['items']} | {100 * row['order_share']:.1f}% | "
                     + " | ".join(cells) + " |")
    totals = [sum(row["planners"][p]["items_placed"] for row in results["orders"]) for p in planners]
    total = sum(row["items"] for row in results["orders"])
    lines.append(f"| all | | {total} | | " + " | ".join(f"{t}/{total}" for t in totals) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--planners", default="smart,smart:blind,exact,dbl,hm",
                        help="comma-separated; NAME:blind is not told the rest of the order")
    parser.add_argument("--resolution-mm", type=float, default=2.0, help="height-map cell (default 2, as the crate's)")
    parser.add_argument("--orders", type=Path, default=ORDERS_JSON, help="BED-BPP orders JSON (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="the measured phi and placement-error draws")
    parser.add_argument("--out", default=None, help="write the results as JSON here")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    bad = [p for p in planners if p.partition(":")[0] not in PLANNERS or p.partition(":")[2] not in ("", "blind")]
    if bad:
        print(f"bench_orders: unknown planner {bad[0]!r} (expected: {', '.join(PLANNERS)}; variant :blind)",
              file=sys.stderr)
        return 2
    if not args.orders.is_file():
        print(f"bench_orders: {args.orders}: no such file (expected a BED-BPP orders JSON: --orders)",
              file=sys.stderr)
        return 2
    results = run(planners, args.resolution_mm / 1e3, args.seed, not args.quiet, args.orders)
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1))
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
