"""Orders and the staging shelf: crates per order for 0-5 shelf slots, told the order and not.

Every order is packed whole, crate after crate (``smartpack.sim.orders.pack_order``), once per
variant, from the same arrival sequence with the same placement-error draws (paired):

- ``K:none`` / ``K:order``: ``K`` shelf slots (``ShelfConfig(K)``, slots of 400 x 300 mm), the
  planner told nothing or the order's goods still to come (and the shelf's items).
- ``K:none@W``: the same with the shelf rule's waste share ``W`` (``ShelfRule``; tuning only).
- ``K:none+keepN`` (or ``K:order+keepN``): ``N`` goods kept on the shelf to choose from
  (``ShelfConfig.keep``; each placement the largest that fits of up to ``N + 1``).
- ``K:none/noswap``: no shelf item goes in first when the held item fits nowhere and the shelf is
  full (``decide_held`` without ``swap``, as the live station asks): the crate closes.
- ``crate-at-a-time``: as before the shelf, ``pack_container`` crate after crate, told nothing
  (``pack_crate_at_a_time``): ``0:none`` must take no more crates.
- ``offline``: the whole order known and sorted by volume, largest first, packed with 0 slots and
  told the order: what knowing everything in advance buys. ``offline:none``: the same sorted order
  packed told nothing (first-fit decreasing with the greedy planner, a fraction of the time).

Workloads (``--workload``): ``catalog`` (catalog goods, every good equally often, the crate,
margin 5 mm, +-3 mm / +-3 deg: the issue's setting), ``tuning`` / ``test`` (the generated
assortments of ``smartpack.sim.assortments``: choose rules on ``tuning`` only, report ``test``)
and ``bed-bpp`` (the five real BED-BPP orders on their roll container or pallet, exact height map).
Simulated orders hold 1-6 crates' worth of goods (``catalog_orders``, ``assortment_orders``).

    nice -n 10 .venv/bin/python benchmarks/bench_shelf.py --workload catalog --orders 8 \\
        --variants 0:none,1:none,2:none,3:none,5:none,0:order,3:order,crate-at-a-time,offline --json out.json

``--write-orders FILE.csv`` writes the workload's orders as an orders CSV for ``smartpack simulate --orders``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from functools import partial
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from smartpack.cli import run_script
from smartpack.orders import Order, ShelfConfig, write_orders_csv
from smartpack.planning.knowledge import Knowledge
from smartpack.planning.shelf import ShelfRule
from smartpack.sim.assortments import CRATE_M, held_out_set, tuning_set
from smartpack.sim.compare import paired_difference
from smartpack.sim.orders import assortment_orders, catalog_orders, pack_crate_at_a_time, pack_order
from smartpack.sim.packing import SENSING, station_for
from smartpack.sim.sweep import _quiet_worker, map_in_processes
from smartpack.sim.world import SimulatedOperator
from smartpack.station import StationConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sibling benchmark scripts
from bench_orders import load_orders  # noqa: E402
from bench_plan import cpu_model  # noqa: E402

WORKLOADS = ("catalog", "tuning", "test", "bed-bpp")
DEFAULT_VARIANTS = "0:none,1:none,2:none,3:none,5:none,0:order,1:order,2:order,3:order,5:order,crate-at-a-time,offline"


class Variant(NamedTuple):
    """One way of packing an order (module docstring)."""

    name: str
    slots: int = 0
    told: str = "none"
    waste_share: float | None = None
    kind: str = "shelf"  # "shelf", "crate-at-a-time" or "offline"
    swap: bool = True
    keep: int = 0

    @classmethod
    def parse(cls, text: str) -> Variant:
        if text in ("crate-at-a-time", "offline", "offline:none"):
            return cls(text, 0, "order" if text == "offline" else "none", None, text.partition(":")[0])
        expected = f"variant {text!r}: expected K:none|order[@W][+keepN][/noswap], crate-at-a-time or offline"
        spec, noswap = (text[: -len("/noswap")], True) if text.endswith("/noswap") else (text, False)
        spec, plus, keep = spec.partition("+keep")
        spec, _, waste = spec.partition("@")
        slots, _, told = spec.partition(":")
        try:
            k = int(slots)
            w = float(waste) if waste else None
            n = int(keep) if plus else 0
        except ValueError:
            raise ValueError(expected) from None
        if told not in ("none", "order") or k < 0 or (w is not None and not w >= 0) or not 0 <= n < max(k, 1):
            raise ValueError(expected + (" (keep N: 0 <= N < K)" if plus else ""))
        return cls(text, k, told, w, "shelf", not noswap, n)



def cases(workload: str, n: int, seed: int) -> list[dict]:
    """The orders of ``workload``: each {"set", "order", "config", "operator", "sensing_exact"}."""
    if workload == "bed-bpp":
        out = []
        for o in load_orders(rng=seed):
            config = station_for(StationConfig(), o["size_m"], margin_m=0.005)
            out.append({"set": f"bed-bpp {o['target']}", "order": Order(o["order"], tuple(o["items"])),
                        "config": config, "operator": SimulatedOperator(0.003, math.radians(3.0)), "exact": True})
        return out[:n] if n else out
    if workload == "catalog":
        config = station_for(StationConfig(), CRATE_M, margin_m=0.005)
        op = SimulatedOperator(0.003, math.radians(3.0))
        return [{"set": "catalog", "order": o, "config": config, "operator": op, "exact": False}
                for o in catalog_orders(n, seed, CRATE_M)]
    out = []
    for i, w in enumerate(tuning_set() if workload == "tuning" else held_out_set()):
        config = station_for(StationConfig(), w.container_size_m, margin_m=w.margin_m)
        op = SimulatedOperator(w.error_m, w.error_rad)
        for o in assortment_orders(w.assortment, n, np.random.default_rng([seed, i]), w.container_size_m):
            out.append({"set": w.name, "order": o, "config": config, "operator": op, "exact": False})
    return out


def run_case(case: dict, variants: list[Variant], planner: str, sensing: str, seed: int, trace: bool = False) -> dict:
    """Every variant packs ``case``'s order; ``case["index"]`` (its place in the workload) seeds the draws."""
    order, config, k = case["order"], case["config"], case["index"]
    sense = "ideal" if case["exact"] else sensing
    row = {"set": case["set"], "order": order.name, "items": len(order.items), "variants": {}}
    for v in variants:
        rng = np.random.default_rng([seed, k])  # the same error draws for every variant (paired)
        t0 = time.perf_counter()
        if v.kind == "crate-at-a-time":
            crates = pack_crate_at_a_time(order, config, planner, operator=case["operator"], sensing=sense, rng=rng,
                                          knowledge=Knowledge())
            occ = [c.occupancy for c in crates]
            dec = [d for c in crates for d in c.decision_s]
            cpu = [d for c in crates for d in c.decision_cpu_s]
            r = {"crates": len(crates), "crate_occupancy": occ, "items_placed": sum(c.items_placed for c in crates),
                 "shelf_moves": 0}
        else:
            o = order
            if v.kind == "offline":
                o = Order(order.name, tuple(sorted(order.items, key=lambda it: -(it.w_m * it.h_m * it.d_m))))
            res = pack_order(o, config, planner, shelf=ShelfConfig(v.slots, keep=v.keep), operator=case["operator"],
                             sensing=sense, rng=rng, knowledge="order" if v.told == "order" else Knowledge(),
                             rule=ShelfRule() if v.waste_share is None else ShelfRule(v.waste_share), swap=v.swap)
            dec, cpu = list(res.decision_s), list(res.decision_cpu_s)
            if trace:
                print(f"{case['set']} order {order.name}, {v.name}: {res.crates} crates "
                      f"({', '.join(f'{100 * o:.1f}%' for o in res.crate_occupancy)})", file=sys.stderr)
                for m in res.moves:
                    slot = f" slot {m.slot + 1}" if m.slot is not None else ""
                    print(f"  item {m.item + 1}, crate {m.crate + 1}: {m.action}{slot} {m.name}: {m.reason}",
                          file=sys.stderr)
            r = {"crates": res.crates, "crate_occupancy": list(res.crate_occupancy), "items_placed": res.items_placed,
                 "shelf_moves": res.shelf_moves, "lower_bound_crates": res.lower_bound_crates,
                 "unstable": res.unstable}
        r["decision_ms_median"] = float(np.median(dec) * 1e3) if dec else math.nan
        r["decision_cpu_ms_median"] = float(np.median(cpu) * 1e3) if cpu else math.nan
        r["wall_s"] = time.perf_counter() - t0
        row["variants"][v.name] = r
    L, W, H = config.container.inner_size_m
    row["lower_bound_crates"] = math.ceil(order.volume_m3 / (L * W * H) - 1e-9)
    return row


def _worker_init() -> None:
    """One thread per worker for OpenCV and the numeric libraries: the pool already uses every core."""
    _quiet_worker()
    cv2.setNumThreads(1)


def closed_mean(occ: list[float]) -> float:
    return float(np.mean(occ[:-1])) if len(occ) > 1 else math.nan


def summarise(rows: list[dict], variants: list[str], base: str = "0:none") -> dict:
    """Per variant: crates, crates over the lower bound and over offline, closed occupancy, moves per item,
    decision time; paired differences (95% t-intervals) against ``base`` and ``offline``."""
    out = {}
    for v in variants:
        rs = [r["variants"][v] for r in rows]
        crates = [x["crates"] for x in rs]
        closed = [o for x in rs for o in x["crate_occupancy"][:-1]]
        s = {
            "orders": len(rs), "crates_mean": float(np.mean(crates)),
            "lower_bound_mean": float(np.mean([r["lower_bound_crates"] for r in rows])),
            "crates_over_lower_bound": float(np.sum(crates) / np.sum([r["lower_bound_crates"] for r in rows])),
            "occupancy_closed_mean": float(np.mean(closed)) if closed else math.nan,
            "closed_crates": len(closed),
            "shelf_moves_per_item": float(np.sum([x["shelf_moves"] for x in rs]) / np.sum([r["items"] for r in rows])),
            "items_lost": int(sum(r["items"] - x["items_placed"] for r, x in zip(rows, rs))),
            "decision_ms_median": float(np.median([x["decision_ms_median"] for x in rs])),
            "decision_cpu_ms_median": float(np.median([x["decision_cpu_ms_median"] for x in rs])),
        }
        ref = "offline" if "offline" in variants else "offline:none" if "offline:none" in variants else None
        if ref is not None:
            off = [r["variants"][ref]["crates"] for r in rows]
            s["offline_reference"] = ref
            s["crates_over_offline"] = float(np.sum(crates) / np.sum(off))
            d = paired_difference(crates, off)
            s["crates_minus_offline"] = [d.mean, d.low, d.high]
        if base in variants and v != base:
            b = [r["variants"][base] for r in rows]
            d = paired_difference(crates, [x["crates"] for x in b])
            s["crates_minus_base"] = [d.mean, d.low, d.high]
            pairs = [(closed_mean(x["crate_occupancy"]), closed_mean(y["crate_occupancy"])) for x, y in zip(rs, b)]
            pairs = [(a, c) for a, c in pairs if not (math.isnan(a) or math.isnan(c))]
            d = paired_difference([a for a, _ in pairs], [c for _, c in pairs])
            s["closed_minus_base"] = [d.mean, d.low, d.high, d.n]
        out[v] = s
    return out


def fmt_ci(d, scale: float = 1.0, digits: int = 1) -> str:
    if d is None or math.isnan(d[0]):
        return "n/a"
    mean, low, high = (scale * x for x in d[:3])
    if math.isnan(low):
        return f"{mean:+.{digits}f}"
    return f"{mean:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"


def markdown(summary: dict, base: str = "0:none") -> str:
    lines = [f"| variant | crates per order | / lower bound | / offline | - offline, crates [95% CI] | "
             f"- {base}, crates [95% CI] | closed crates full | - {base}, points [95% CI] (orders) | "
             "shelf moves per item | decision ms median, wall / CPU |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for v, s in summary.items():
        closed = s.get("closed_minus_base")
        over = f"{s['crates_over_offline']:.2f}" if "crates_over_offline" in s else "n/a"
        lines.append(
            f"| {v} | {s['crates_mean']:.2f} | {s['crates_over_lower_bound']:.2f} | "
            f"{over} | {fmt_ci(s.get('crates_minus_offline'), 1, 2)} | "
            f"{fmt_ci(s.get('crates_minus_base'), 1, 2)} | {100 * s['occupancy_closed_mean']:.1f}% | "
            f"{fmt_ci(closed, 100)}{f' ({closed[3]})' if closed else ''} | {s['shelf_moves_per_item']:.2f} | "
            f"{s['decision_ms_median']:.1f} / {s['decision_cpu_ms_median']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workload", choices=WORKLOADS, default="catalog")
    parser.add_argument("--orders", type=int, default=8,
                        help="orders per assortment (catalog: in all; bed-bpp: at most, 0 = all five)")
    parser.add_argument("--variants", default=DEFAULT_VARIANTS, help="comma-separated (module docstring)")
    parser.add_argument("--planner", default="smart")
    parser.add_argument("--sensing", choices=SENSING, default="ideal",
                        help="ideal: the exact height map (default); rendered: D435-simulated frames (bed-bpp: ideal)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="write the results here")
    parser.add_argument("--write-orders", metavar="FILE.csv", default=None,
                        help="write the workload's orders as an orders CSV (smartpack simulate --orders) and stop")
    parser.add_argument("--jobs", type=int, default=None,
                        help="processes, one order each at a time (default: every core)")
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--trace", action="store_true",
                        help="list every shelf move and crate close of every order and variant (on stderr)")
    args = parser.parse_args(argv)
    try:
        variants = [Variant.parse(v.strip()) for v in args.variants.split(",") if v.strip()]
        if args.orders < 0:
            raise ValueError(f"--orders expects a non-negative integer, got {args.orders}")
        if args.jobs is not None and args.jobs < 1:
            raise ValueError(f"--jobs expects at least 1, got {args.jobs}")
    except ValueError as exc:
        print(f"bench_shelf: {exc}", file=sys.stderr)
        return 2
    cv2.setNumThreads(1)
    t0 = time.time()
    all_cases = cases(args.workload, args.orders, args.seed)
    if args.write_orders:
        write_orders_csv(args.write_orders, [c["order"] for c in all_cases])
        print(f"bench_shelf: {len(all_cases)} orders written to {args.write_orders}", file=sys.stderr)
        return 0
    def progress(r: dict) -> None:
        done[0] += 1
        if not args.quiet:
            print(f"bench_shelf: {done[0]}/{len(all_cases)} {r['set']} {r['order']} ({r['items']} items, "
                  f"lower bound {r['lower_bound_crates']}): "
                  + ", ".join(f"{v} {x['crates']}" for v, x in r["variants"].items()), file=sys.stderr, flush=True)

    done = [0]
    # one order per task; each order's draws depend on its index only, so the rows are those of one process
    run = partial(run_case, variants=variants, planner=args.planner, sensing=args.sensing, seed=args.seed,
                  trace=args.trace)
    rows = map_in_processes(run, [dict(c, index=k) for k, c in enumerate(all_cases)], args.jobs, progress,
                            initializer=_worker_init)
    names = [v.name for v in variants]
    summary = summarise(rows, names)
    out = {"command": " ".join(sys.argv), "machine": {"cpu": cpu_model(), "cores": os.cpu_count(),
                                                      "python": platform.python_version(),
                                                      "load_average_end": os.getloadavg()},
           "workload": args.workload, "planner": args.planner, "sensing": args.sensing, "seed": args.seed,
           "wall_s": time.time() - t0, "summary": summary, "orders": rows}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    print(markdown(summary))
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
