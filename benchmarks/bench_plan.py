"""Planning benchmark: every planner side by side on the same item sequences.

Workloads (docs/benchmarks.md, "Planning"):

- catalog: the paper's Table 2 setting. Containers of random catalog goods (600 x 400 x 300 mm
  crate), margin 5 mm, placement error +-3 mm / +-3 deg, rendered sensing (the planner sees the
  height map built from a simulated D435 frame of the container).
- rs: the RS-like setting. A 400 mm cube, item sides drawn from {80, 120, 160, 200} mm, ideal
  sensing, no placement error, margin 0.

Every planner packs the same item sequences with the same operator-error and sensor-noise draws.

``--set-aside tall|any`` is an analysis of what closes the containers, not the benchmark: an item
with no feasible placement that is tall (190 mm or more: bottles and litre cartons, which need the
crate's lowest 110 mm) or any item is set aside instead of closing the container, and ten such
items in a row close it (``pack_container(set_aside=...)``). ``--top-rule paper`` lets items stick
out of the top, as the paper's section 5.2 does; ``--faces any`` lets the operator lay each item on
any face (the planner plans each and keeps its lowest cost). ``--order height|volume`` packs each
catalog container offline: a whole order of ``ORDER_ITEMS`` items, known in advance and sorted
(tallest or largest first), every item tried and those that do not fit set aside. ``--fallback
exact`` asks ``exact`` (eq. (1), no support test, as the paper's feasible area has none) for an item the
planner finds no feasible placement for, before the container closes. These are analyses too: they
bound what an online planner could pack, not what the station does.

    .venv/bin/python benchmarks/bench_plan.py --catalog-containers 10 --rs-sequences 100 --out bench_plan.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import sys
import time
from itertools import islice
from pathlib import Path

import cv2
import numpy as np

from smartpack.cli import run_script
from smartpack.items import catalog_goods, catalog_stream, cube_assortment, random_cube_items
from smartpack.planning import PLANNERS, get_planner
from smartpack.planning.knowledge import Knowledge
from smartpack.sim.d435 import D435Model
from smartpack.sim.packing import CATALOG_ORDER_ITEMS, FACES, TOP_RULES, Analysis, pack_container, station_for
from smartpack.sim.world import SimulatedOperator
from smartpack.station import StationConfig

TALL_M = 0.190  # --set-aside tall: goods this tall need a rest height of at most 110 mm in the crate
SET_ASIDE = {"none": None, "tall": lambda item: item.d_m >= TALL_M, "any": lambda item: True}
ORDER_ITEMS = 120  # --order: items per offline order, about two crates' volume of catalog goods (1.17 L each)
ORDERS = {  # --order: the sort key of an offline order (largest first)
    "height": lambda item: (item.d_m, item.w_m * item.h_m),
    "volume": lambda item: item.w_m * item.h_m * item.d_m,
}
VARIANTS = ("", "literal", "blind", "order", "penalty")  # NAME:VARIANT (--planners)
PAPER = {"occupancy_mean": 0.632, "decision_ms_mean": 293.5, "decision_ms_max": 346.7}  # Table 2


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def stats(values) -> dict:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {k: math.nan for k in ("min", "max", "mean", "std", "median")}
    return {"min": float(a.min()), "max": float(a.max()), "mean": float(a.mean()), "std": float(a.std()),
            "median": float(np.median(a))}


def volume_inside(boxes, size_m) -> float:
    """m^3 of the placed boxes below the container's top (all of it unless ``--top-rule paper``)."""
    H = size_m[2]
    return sum(b.volume_m3 * min(max(H - b.z_bottom_m, 0.0), b.sz_m) / b.sz_m for b in boxes)


def with_depth_mode(config: StationConfig, mode: str) -> StationConfig:
    """The container camera at another D435 depth mode (e.g. ``848x480``): intrinsics scaled."""
    w, h = (int(v) for v in mode.lower().split("x"))
    i = config.container_camera.intrinsics
    sx, sy = w / i.width, h / i.height
    scaled = dataclasses.replace(
        i, width=w, height=h, fx=i.fx * sx, fy=i.fy * sy,
        ppx=(i.ppx + 0.5) * sx - 0.5, ppy=(i.ppy + 0.5) * sy - 0.5,
    )
    cam = dataclasses.replace(config.container_camera, intrinsics=scaled)
    return dataclasses.replace(config, container_camera=cam)


def with_fallback(first, second, used: list):
    """A planner function: ``first``'s placement, or where it finds none ``second``'s (each use appended to
    ``used``); ``--fallback``."""
    def plan(hm, item, config, rng=None, goods=()):
        p = first(hm, item, config, rng=rng, goods=goods)
        if p:
            return p
        q = second(hm, item, config, rng=rng, goods=goods)
        if q:
            used.append(item.name)
        return q if q else p
    return plan


def run_workload(name: str, planners: list[str], n: int, seed: int, resolution_m: float, progress: bool,
                 depth_mode: str = "1280x720", catalog_sensing: str = "rendered", set_aside: str = "none",
                 top_rule: str = "item", faces: str = "held", order: str = "arrival", fallback: str = "") -> dict:
    cv2.setNumThreads(1)  # one core per workload: decision times comparable, CPU time = the decision's
    camera_model = None
    base = with_depth_mode(StationConfig(), depth_mode)
    if name == "catalog":
        config = station_for(base, (0.6, 0.4, 0.3), margin_m=0.005)
        operator, sensing = SimulatedOperator(0.003, math.radians(3.0)), catalog_sensing
        if sensing == "clean":  # rendered by a D435 without noise or edge artefacts: what the view alone costs
            sensing, camera_model = "rendered", D435Model().ideal
    else:
        config = station_for(base, (0.4, 0.4, 0.4), margin_m=0.0)
        operator, sensing = SimulatedOperator(0.0, 0.0), "ideal"
    config = dataclasses.replace(config, planning=dataclasses.replace(config.planning, resolution_m=resolution_m))
    size = config.container.inner_size_m
    # The assortment the items come from: catalog_stream and random_cube_items draw every good equally often
    # (random_cube_items draws each side: a box's frequency is its number of side permutations).
    assortment = Knowledge.assortment(catalog_goods(size) if name == "catalog" else cube_assortment())
    out = {}
    for spec in planners:
        # A fresh seed tree per planner: spawning mutates a SeedSequence, so sharing one would hand
        # each planner other items, errors and noise.
        streams = np.random.SeedSequence([seed, 0 if name == "catalog" else 1]).spawn(n)
        planner, _, variant = spec.partition(":")
        run_config = config
        # blind: told nothing; order: told the items still to come; else: the assortment
        run_knowledge = {"blind": Knowledge(), "order": "order"}.get(variant, assortment)
        if variant == "literal":  # eq. (1) read literally: no wall segments
            run_config = dataclasses.replace(config, planning=dataclasses.replace(config.planning, eq1_walls="none"))
        if variant == "penalty":  # DE with the 1,000,000 penalty alone, no constraint handling
            run_config = dataclasses.replace(config, planning=dataclasses.replace(config.planning,
                                                                                   de_constraint="penalty"))
        t0 = time.perf_counter()
        occ, inside, dec, cpu, hmt, placed, reasons, unstable, aside = [], [], [], [], [], [], [], 0, 0
        standing: list[float] = []  # the occupancy without what would tip and what rests on it (World.standing)
        fell_back: list[str] = []  # --fallback: the items the fallback planner placed
        for c, ss in enumerate(streams):
            items_ss, run_ss = ss.spawn(2)
            offline = {}
            if name == "catalog":
                items = catalog_stream(np.random.default_rng(items_ss), size)
                if order != "arrival":  # offline: the whole order sorted, every item tried, the rest set aside
                    order_items = [next(items) for _ in range(ORDER_ITEMS)]
                    items = sorted(order_items, key=ORDERS[order], reverse=True)
                    offline = {"set_aside": SET_ASIDE["any"], "set_aside_in_a_row": ORDER_ITEMS + 1}
                elif variant == "order":  # a finite order, as simulate --knowledge order
                    items = list(islice(items, CATALOG_ORDER_ITEMS))
            else:
                items = random_cube_items(200, np.random.default_rng(items_ss))
            told = run_knowledge
            if offline and variant != "blind":
                told = "order"  # offline: told the order (unless blind)
            analysis = Analysis(**({"set_aside": SET_ASIDE[set_aside]} | offline), top_rule=top_rule, faces=faces)
            plan = with_fallback(get_planner(planner), get_planner(fallback), fell_back) if fallback else planner
            r = pack_container(items, run_config, plan, operator=operator, sensing=sensing, knowledge=told,
                               rng=np.random.default_rng(run_ss), seq=str(c), camera_model=camera_model,
                               analysis=analysis)
            occ.append(r.occupancy)
            standing.append(r.standing_occupancy)
            inside.append(volume_inside(r.boxes, size) / (size[0] * size[1] * size[2]))
            dec.extend(r.decision_s)
            cpu.extend(r.decision_cpu_s)
            hmt.extend(r.heightmap_s)
            placed.append(r.items_placed)
            reasons.append(r.closed_reason)
            unstable += r.unstable
            aside += r.set_aside
            if progress:
                print(f"bench_plan: {name} {spec} {c + 1}/{n}: occupancy {100 * r.occupancy:.1f}%",
                      file=sys.stderr, flush=True)
        out[spec] = {
            "occupancy": stats(occ),
            "occupancy_inside": stats(inside),
            "occupancy_standing": stats(standing),
            "decision_ms": stats(np.asarray(dec) * 1e3),
            "decision_cpu_ms": stats(np.asarray(cpu) * 1e3),
            "heightmap_ms": stats(np.asarray(hmt) * 1e3),
            "items_placed": stats(placed),
            "decisions": len(dec),
            "unstable_share": unstable / max(sum(placed), 1),
            "set_aside_per_container": aside / n,
            "wall_s": time.perf_counter() - t0,
            "occupancy_per_container": occ,
            "closed": reasons,
        }
        if fallback:
            out[spec]["fallback"] = {"planner": fallback, "placements": len(fell_back)}
    if camera_model is not None:
        sensing = "rendered (artefact-free camera)"
    return {"containers": n, "sensing": sensing, "depth_mode": depth_mode, "set_aside": set_aside, "top_rule": top_rule,
            "faces": faces, "order": order if name == "catalog" else "arrival",
            "container_mm": [round(v * 1e3) for v in size],
            "margin_mm": config.planning.margin_m * 1e3, "error_mm": operator.error_m * 1e3,
            "error_deg": math.degrees(operator.error_rad), "resolution_mm": resolution_m * 1e3,
            "planners": out}


def markdown(results: dict) -> str:
    lines = []
    for name, w in results["workloads"].items():
        lines.append(f"### {name}: {w['containers']} containers, {'x'.join(map(str, w['container_mm']))} mm, "
                     f"margin {w['margin_mm']:g} mm, error +-{w['error_mm']:g} mm / +-{w['error_deg']:g} deg, "
                     f"{w['sensing']} sensing"
                     + (f" ({w['depth_mode']} depth)" if w["sensing"].startswith("rendered") else "")
                     + f", {w['resolution_mm']:g} mm cells"
                     + ("" if w.get("set_aside", "none") == "none" else
                        f"; analysis, not the benchmark: {w['set_aside']} items that do not fit set aside")
                     + ("" if w.get("top_rule", "item") == "item" else
                        "; analysis, not the benchmark: the paper's top rule (items may stick out of the top)")
                     + ("" if w.get("faces", "held") == "held" else
                        "; analysis, not the benchmark: items may be laid on any face")
                     + ("" if w.get("order", "arrival") == "arrival" else
                        f"; analysis, not the benchmark: offline, orders of {ORDER_ITEMS} items sorted by "
                        f"{w['order']}, what does not fit set aside"))
        paper_top = w.get("top_rule", "item") == "paper"
        offline = w.get("order", "arrival") != "arrival"
        analysis = w.get("set_aside", "none") != "none" or paper_top or w.get("faces", "held") != "held" or offline
        lines.append("")
        lines.append("| planner | occupancy mean | std | min | max | decision ms mean | std | min | max | median |"
                     " CPU ms median | items/container | would tip |" + (" set aside/container |" if analysis else "")
                     + (" occupancy inside H_max |" if paper_top else ""))
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if analysis else "")
                     + ("---|" if paper_top else ""))
        for planner, r in w["planners"].items():
            o, d = r["occupancy"], r["decision_ms"]
            lines.append(
                f"| {planner} | {100 * o['mean']:.1f}% | {100 * o['std']:.1f} | {100 * o['min']:.1f} | "
                f"{100 * o['max']:.1f} | {d['mean']:.1f} | {d['std']:.1f} | {d['min']:.1f} | {d['max']:.1f} | "
                f"{d['median']:.1f} | {r['decision_cpu_ms']['median']:.1f} | {r['items_placed']['mean']:.1f} | "
                f"{100 * r['unstable_share']:.1f}% |" + (f" {r['set_aside_per_container']:.1f} |" if analysis else "")
                + (f" {100 * r['occupancy_inside']['mean']:.1f}% |" if paper_top else "")
            )
        if name == "catalog" and not analysis:
            lines.append(f"| paper (DE, Table 2) | {100 * PAPER['occupancy_mean']:.1f}% | | | | "
                         f"{PAPER['decision_ms_mean']:.1f} | | | {PAPER['decision_ms_max']:.1f} | | | | |")
            hm = next(iter(w["planners"].values()))["heightmap_ms"]
            lines.append("")
            what = "D435 render + height map" if w["sensing"].startswith("rendered") else "exact height map"
            lines.append(f"Sensing ({what}, not in the decision time): "
                         f"{hm['mean']:.1f} ms mean, {hm['max']:.1f} ms max.")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--planners", default=",".join(PLANNERS),
                        help="comma-separated; NAME:literal reads eq. (1) literally, NAME:blind is told nothing, "
                             "NAME:order the order (catalog: an order of the stream's first "
                             f"{CATALOG_ORDER_ITEMS} items), NAME the assortment; de:penalty has no constraint "
                             "handling (default: all)")
    parser.add_argument("--rs-planners", default=None, help="planners of the RS-like workload (default: --planners)")
    parser.add_argument("--depth-mode", default="1280x720",
                        help="container camera depth stream for rendered sensing (D435 modes: 1280x720, 848x480)")
    parser.add_argument("--catalog-containers", type=int, default=10, help="0 skips the catalog workload")
    parser.add_argument("--catalog-sensing", choices=("rendered", "clean", "ideal"), default="rendered",
                        help="ideal: the exact height map (fast, for many containers; not the paper's setting); "
                             "clean: rendered by a D435 without noise or edge artefacts")
    parser.add_argument("--rs-sequences", type=int, default=100, help="0 skips the RS-like workload")
    parser.add_argument("--set-aside", choices=tuple(SET_ASIDE), default="none",
                        help="analysis: set aside tall (>= 190 mm) or any items that do not fit instead of "
                             "closing the container (default none: the benchmark)")
    parser.add_argument("--top-rule", choices=TOP_RULES, default="item",
                        help="analysis: paper = the paper's section 5.2 rule, an item is feasible while it rests "
                             "below H_max and may stick out of the top (default item: its top stays under H_max)")
    parser.add_argument("--faces", choices=FACES, default="held",
                        help="analysis: any = the operator may lay each item on any face, the planner picks "
                             "(default held: as held, as the station places them)")
    parser.add_argument("--order", choices=("arrival", *ORDERS), default="arrival",
                        help=f"analysis: pack each catalog container offline from a known order of {ORDER_ITEMS} "
                             "items sorted tallest (height) or largest (volume) first, setting aside what does not "
                             "fit (default arrival: online, the benchmark)")
    parser.add_argument("--fallback", default="", metavar="NAME",
                        help="analysis: where a planner finds no feasible placement, NAME plans the item before "
                             "the container closes (exact: eq. (1) with no support test; what the support check "
                             "costs under a rule)")
    parser.add_argument("--resolution-mm", type=float, default=2.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write all results as JSON here")
    parser.add_argument("--jobs", type=int, default=1, help="2: run the two workloads in parallel processes")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    rs_planners = [p.strip() for p in (args.rs_planners or args.planners).split(",") if p.strip()]
    unknown = [p for p in planners + rs_planners
               if p.partition(":")[0] not in PLANNERS or p.partition(":")[2] not in VARIANTS
               or p.partition(":")[2] == "penalty" and p.partition(":")[0] != "de"]
    if unknown:
        print(f"bench_plan: unknown planner {unknown[0]!r} (expected: {', '.join(PLANNERS)}; "
              "variants :literal, :blind, :order, de:penalty)", file=sys.stderr)
        return 2
    if args.faces == "any" and args.top_rule == "paper":
        print("bench_plan: --faces any and --top-rule paper cannot be combined", file=sys.stderr)
        return 2
    if args.fallback and args.fallback not in PLANNERS:
        print(f"bench_plan: --fallback: unknown planner {args.fallback!r} (expected: {', '.join(PLANNERS)})",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    results = {"machine": {"cpu": cpu_model(), "cores": __import__("os").cpu_count(),
                           "python": platform.python_version()},
               "seed": args.seed, "workloads": {}}
    jobs = [(name, pl, n, args.seed, args.resolution_mm / 1e3, not args.quiet, args.depth_mode, args.catalog_sensing,
             args.set_aside, args.top_rule, args.faces, args.order, args.fallback)
            for name, pl, n in (("catalog", planners, args.catalog_containers), ("rs", rs_planners, args.rs_sequences))
            if n > 0]
    if args.jobs > 1 and len(jobs) > 1:
        from multiprocessing import get_context

        with get_context("spawn").Pool(min(args.jobs, len(jobs))) as pool:
            outputs = pool.starmap(run_workload, jobs)
    else:
        outputs = [run_workload(*job) for job in jobs]
    for job, out in zip(jobs, outputs):
        results["workloads"][job[0]] = out
    results["wall_s"] = time.perf_counter() - t0
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1))
    print(markdown(results))
    print(f"machine: {results['machine']['cpu']}, {results['machine']['cores']} cores; "
          f"total {results['wall_s'] / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
