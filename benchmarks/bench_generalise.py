"""Planners on goods they were not tuned on: generated assortments and the fixed workloads, paired.

Sets (``smartpack/sim/assortments.py``, docs/benchmarks.md "Planning on unseen goods"): ``tuning``
(8 generated assortments, seeds 1000-1007: choose weights and rules here), ``test`` (8, seeds
2000-2007: report, never tune), ``fresh`` (8, seeds 3000-3007: a second test set), ``fixed``
(catalog, RS-like, cut sequences, BED-BPP cases) and
``all``. Every planner packs the same containers (same items, same error draws, same noise); the
table gives each planner's occupancy mean and the 95% t-interval of its paired difference to the
first planner listed (the baseline, default ``smart``; ``--baseline`` names another). "would tip"
counts the placements whose centre is not over what they rest on; the simulated world keeps them
where they were put, so the occupancy counts them. "standing" is the mean occupancy without them
and without what rests on them (``World.standing``): the part of the packing that would hold.

``--knowledge`` says what every planner is told unless its name says otherwise (``smart:order``,
``smart:none``, ``smart:blind`` = none): ``none``, ``assortment`` (the goods by frequency, ``Workload.knowledge``)
or ``order`` (the items still to come, ``pack_container(knowledge="order")``).

    nice -n 10 .venv/bin/python benchmarks/bench_generalise.py --set tuning --planners smart,de,dbl,hm \
        --containers 20 --sensing ideal --json generalise.json

``--baseline P`` takes the differences to planner ``P`` instead; ``--table RUN.json`` prints a stored
run's tables again (against ``--baseline``, default the run's own) without packing anything:

    .venv/bin/python benchmarks/bench_generalise.py --table generalise.json --baseline smart:none

One task per (assortment, container) on every core (``--jobs``), or on a Ray cluster
(``--ray-address ADDR`` or ``auto``; ``pip install -e '.[ray]'``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import sys
import time
from pathlib import Path

from smartpack.cli import run_script
from smartpack.sim.assortments import SETS, Workload, workload_set
from smartpack.sim.packing import SENSING
from smartpack.sim.sweep import KNOWLEDGE, PlannerSpec, Task, default_jobs, run_tasks, summarise
from smartpack.station import StationConfig

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sibling benchmark scripts
from bench_orders import ORDERS_JSON  # noqa: E402
from bench_plan import cpu_model  # noqa: E402

MEASURES = {"occupancy": "occupancy", "standing": "standing_occupancy"}
"""``--measure``: the per-container figure the tables give."""


def pct(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{100 * v:+.1f}"


def _mean_percent(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{100 * v:.1f}%"


def setting(w: Workload) -> dict:
    """What a table's heading says of workload ``w``, as a run stores it: the crate's sides, the margin
    and the placement error (mm, deg), and the number of goods (None: no assortment)."""
    return {"container_mm": [round(1e3 * v, 3) for v in w.container_size_m], "margin_mm": round(1e3 * w.margin_m, 3),
            "error_mm": round(1e3 * w.error_m, 3), "error_deg": round(math.degrees(w.error_rad), 6),
            "goods": len(w.assortment.goods) if w.assortment is not None else None}


def markdown(summary: dict, settings: dict, baseline: str) -> str:
    """The run's tables; ``settings``: each workload's ``setting``."""
    lines = []
    for name, s in summary.items():
        st = settings[name]
        size = "x".join(f"{v:.0f}" for v in st["container_mm"])
        lines.append(f"### {name}: {s['containers']} containers, {size} mm, margin {st['margin_mm']:g} mm, "
                     f"error +-{st['error_mm']:g} mm / +-{st['error_deg']:g} deg, {s['sensing']} sensing"
                     + (f", {st['goods']} goods" if st["goods"] is not None else ""))
        lines.append("")
        lines.append(f"| planner | told | occupancy mean | std | - {baseline} (points) | 95% CI | items/container |"
                     " decision ms median, wall | CPU | would tip | standing |")
        lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for p, r in s["planners"].items():
            ci = "" if p == baseline or math.isnan(r["diff_low"]) else f"[{pct(r['diff_low'])}, {pct(r['diff_high'])}]"
            lines.append(f"| {p} | {r['knowledge']} | {100 * r['occupancy_mean']:.1f}% | "
                         f"{100 * r['occupancy_std']:.1f} | {'' if p == baseline else pct(r['diff_mean'])} | {ci} | "
                         f"{r['items_placed_mean']:.1f} | {r['decision_ms_median']:.1f} | "
                         f"{r.get('decision_cpu_ms_median', math.nan):.1f} | {r['unstable']} | "
                         f"{_mean_percent(r.get('standing_mean', math.nan))} |")
        lines.append("")
    planners = list(next(iter(summary.values()))["planners"]) if summary else []
    if len(summary) > 1 and len(planners) > 1:
        lines.append(f"Against {baseline}, over {len(summary)} workloads (95% CI of the paired difference):")
        lines.append("")
        lines.append("| planner | mean of the workload means | above | overlapping zero | below "
                     "| 5+ points below (by the mean) |")
        lines.append("|---|---|---|---|---|---|")
        for p in (p for p in planners if p != baseline):
            rows = [s["planners"][p] for s in summary.values()]
            above = sum(r["diff_low"] > 0 for r in rows)
            below = sum(r["diff_high"] < 0 for r in rows)
            mean = sum(r["occupancy_mean"] for r in rows) / len(rows)
            five_below = sum(r["diff_mean"] <= -0.05 for r in rows)
            lines.append(f"| {p} | {100 * mean:.1f}% | {above} | {len(rows) - above - below} | {below} "
                         f"| {five_below} |")
        lines.append("")
    return "\n".join(lines)


def _is_setting(v) -> bool:
    """True when ``v`` is a ``setting`` as a run stores it."""
    num = (int, float)
    return (isinstance(v, dict) and isinstance(v.get("container_mm"), list) and len(v["container_mm"]) == 3
            and all(isinstance(x, num) for x in v["container_mm"])
            and all(isinstance(v.get(k), num) for k in ("margin_mm", "error_mm", "error_deg"))
            and "goods" in v and (v["goods"] is None or isinstance(v["goods"], int)))


def print_stored(path: Path, baseline: str | None, bed_bpp: Path, measure: str = "occupancy") -> int:
    """Print the tables of the run stored at ``path`` against ``baseline`` (None: the run's own), of
    ``measure`` (``MEASURES``); ValueError says what is wrong with the file."""
    try:
        run = json.loads(path.read_text())
        results, planners, name = run["containers_raw"], run["planners"], run["set"]
        if not (isinstance(planners, list) and planners and all(isinstance(p, str) for p in planners)):
            raise TypeError("planners")
        baseline = run.get("baseline", planners[0]) if baseline is None else baseline
    except OSError as exc:
        raise ValueError(f"--table: {path}: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, AttributeError):
        raise ValueError(f"--table: {path}: not a bench_generalise.py run") from None
    if baseline not in planners:
        raise ValueError(f"--baseline: {baseline!r} is not in the run (it has: {', '.join(planners)})")
    try:
        workloads = {w.name: w for w in workload_set(name, bed_bpp)}
    except (ValueError, TypeError) as exc:
        raise ValueError(f"--table: {path}: {exc}") from None
    key = MEASURES[measure]
    if measure != "occupancy" and not all(isinstance(r, dict) and isinstance(r.get("planners"), dict) and all(
            isinstance(v, dict) and key in v for v in r["planners"].values()) for r in results):
        raise ValueError(f"--measure {measure}: {path}: its containers hold no {key}")
    try:
        summary = summarise(results, baseline, key)
    except (KeyError, TypeError, IndexError, ValueError, AttributeError):
        raise ValueError(f"--table: {path}: its containers are not a bench_generalise.py run's") from None
    if not summary:
        raise ValueError(f"--table: {path}: the run holds no containers")
    missing = [w for w in summary if w not in workloads]
    if missing:
        raise ValueError(f"--table: {path}: workload {missing[0]!r} is not in set {name}")
    stored = run.get("assortments") if isinstance(run.get("assortments"), dict) else {}
    settings, unstored = {}, []
    for w in summary:
        own = run["settings"].get(w) if isinstance(run.get("settings"), dict) else None
        if not _is_setting(own):  # a run from before runs stored their settings: today's
            unstored.append(w)
            own = setting(workloads[w])
        a = stored.get(w)  # the goods count of the run's own assortment
        goods = len(a["goods"]) if isinstance(a, dict) and isinstance(a.get("goods"), list) else own["goods"]
        settings[w] = {**own, "goods": goods}
    header = header_line(name, run.get("sensing"), run.get("knowledge"), run.get("seed"), run.get("resolution_mm"))
    print(f"{path}: {header}" + (f"; the tables give the {measure} occupancy" if measure != "occupancy" else "") + "\n")
    print(markdown(summary, settings, baseline))
    drawn = [w for w in summary if w in stored and workloads[w].assortment is not None
             and stored[w] != workloads[w].assortment.to_json()]
    if drawn:
        print(f"note: the goods of {', '.join(drawn)} are not the ones the generator draws today; the tables give "
              "the run's own goods count\n")
    if unstored:
        which = "its workloads" if len(unstored) == len(summary) else ", ".join(unstored)
        print(f"note: the run stores no usable container, margin and error for {which}; the tables give today's\n")
    machine, wall = run.get("machine"), run.get("wall_s")
    if isinstance(machine, dict) and isinstance(wall, (int, float)):
        print(machine_line(machine, run.get("jobs"), run.get("ray_address"), wall))
    return 0


def header_line(set_name: str, sensing, knowledge, seed, resolution_mm) -> str:
    """The table's first line: which containers, how sensed, what the planners were told."""
    cells = f"{resolution_mm:g}" if isinstance(resolution_mm, (int, float)) else f"{resolution_mm}"
    return (f"{set_name} set, {sensing} sensing, told {knowledge} (unless the planner says), seed {seed}, "
            f"{cells} mm cells")


def machine_line(machine: dict, jobs, ray_address, wall_s: float) -> str:
    """The table's last line: the machine, where the tasks ran and the run's wall time."""
    where = f"Ray at {ray_address}" if ray_address else f"{jobs} process{'es' if jobs != 1 else ''}"
    return (f"machine: {machine.get('cpu')}, {machine.get('cores')} cores, Python {machine.get('python')}; "
            f"{where}; {wall_s / 60:.1f} min")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=SETS, default="tuning", help="which workloads (default tuning)")
    parser.add_argument("--planners", default="smart,de,dbl,hm",
                        help="comma-separated, the first is the baseline unless --baseline; "
                             "NAME:none|assortment|order overrides --knowledge (NAME:blind = none), NAME:literal, "
                             "de:penalty as bench_plan.py; smart+k=v+k=v: smart with those SmartParams fields")
    parser.add_argument("--knowledge", choices=KNOWLEDGE, default="assortment",
                        help="what the planners are told (default assortment, as bench_plan.py)")
    parser.add_argument("--containers", type=int, default=20, help="containers per workload (default 20)")
    parser.add_argument("--sensing", choices=SENSING, default="ideal",
                        help="ideal: the exact height map; rendered: from a simulated D435 frame (slow); "
                             "workloads without placement error (rs, cut) always use the exact one")
    parser.add_argument("--resolution-mm", type=float, default=2.0)
    parser.add_argument("--seed", type=int, default=0, help="the containers' items, errors and noise")
    parser.add_argument("--workloads", default=None, help="comma-separated names: only these of the set")
    parser.add_argument("--jobs", type=int, default=None, help="processes (default: every core)")
    parser.add_argument("--ray-address", default=None, help="run on this Ray cluster (or auto) instead")
    parser.add_argument("--bed-bpp", type=Path, default=ORDERS_JSON, help="the BED-BPP orders JSON (default: "
                        "the copy in benchmarks/data/bed-bpp/)")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--baseline", default=None, help="the planner the differences are taken to (default: "
                        "the first of --planners)")
    parser.add_argument("--table", type=Path, default=None, metavar="RUN.json",
                        help="print this stored run's tables (against --baseline) instead of packing; "
                             "takes no other option but --bed-bpp and --measure")
    parser.add_argument("--measure", choices=MEASURES, default="occupancy",
                        help="with --table: the tables of the occupancy (default) or of the standing occupancy")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)

    def fail(msg: str) -> int:
        print(f"bench_generalise: {msg}", file=sys.stderr)
        return 2

    if args.table is not None:
        packing = ("set", "planners", "knowledge", "containers", "sensing", "resolution_mm", "seed", "workloads",
                   "jobs", "ray_address", "json", "quiet")
        given = [f for f in packing if getattr(args, f) != parser.get_default(f)]
        if given:
            return fail(f"--table prints a stored run: --{given[0].replace('_', '-')} does not go with it")
        try:
            return print_stored(args.table, args.baseline, args.bed_bpp, args.measure)
        except ValueError as exc:
            return fail(str(exc))

    if args.measure != "occupancy":
        return fail("--measure: goes with --table (a run's tables give the occupancy, with a standing column)")
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    if not planners:
        return fail("--planners: expected at least one planner")
    try:
        for p in planners:
            PlannerSpec.parse(p)
    except ValueError as exc:
        return fail(str(exc))
    if len(set(planners)) != len(planners):
        return fail(f"--planners: a planner is listed twice ({args.planners})")
    baseline = planners[0] if args.baseline is None else args.baseline
    if baseline not in planners:
        return fail(f"--baseline: {baseline!r} is not one of --planners ({args.planners})")
    if args.containers < 1:
        return fail(f"--containers: expected at least 1, got {args.containers}")
    if args.jobs is not None and args.jobs < 1:
        return fail(f"--jobs: expected at least 1, got {args.jobs}")
    if not args.resolution_mm > 0:
        return fail(f"--resolution-mm: expected a positive size, got {args.resolution_mm}")
    if args.bed_bpp is not None and not args.bed_bpp.is_file():
        return fail(f"--bed-bpp: {args.bed_bpp}: no such file")
    try:
        workloads = workload_set(args.set, args.bed_bpp)
    except ValueError as exc:
        return fail(str(exc))
    if args.workloads:
        wanted = [w.strip() for w in args.workloads.split(",") if w.strip()]
        unknown = [w for w in wanted if w not in {x.name for x in workloads}]
        if unknown:
            return fail(f"--workloads: no workload {unknown[0]!r} in set {args.set} (it has: "
                        f"{', '.join(w.name for w in workloads)})")
        workloads = [w for w in workloads if w.name in wanted]
    tasks = [Task(w, c, tuple(planners), args.knowledge, args.sensing, args.seed, args.resolution_mm / 1e3)
             for w in workloads for c in range(args.containers)]
    done = [0]

    def progress(r: dict) -> None:
        done[0] += 1
        if not args.quiet:
            occ = ", ".join(f"{p} {100 * v['occupancy']:.1f}%" for p, v in r["planners"].items())
            print(f"bench_generalise: {done[0]}/{len(tasks)} {r['workload']} #{r['container']}: {occ}",
                  file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    jobs = default_jobs() if args.jobs is None else args.jobs
    try:
        results = run_tasks(tasks, jobs, args.ray_address, progress)
    except RuntimeError as exc:  # ray missing
        return fail(str(exc))
    wall = time.perf_counter() - t0
    summary = summarise(results, baseline)
    settings = {w.name: setting(w) for w in workloads}
    out = {"machine": {"cpu": cpu_model(), "cores": default_jobs(), "python": platform.python_version()},
           "set": args.set, "planners": planners, "baseline": baseline, "knowledge": args.knowledge,
           "sensing": args.sensing, "seed": args.seed, "containers": args.containers,
           "resolution_mm": args.resolution_mm, "jobs": None if args.ray_address else jobs,
           "ray_address": args.ray_address, "wall_s": wall,
           "assortments": {w.name: w.assortment.to_json() for w in workloads if w.assortment is not None},
           "settings": settings,
           # what each smart spec and the station meant on the day: a default changed later changes what a spec is
           "smart_params": {p: dataclasses.asdict(q) for p in planners
                            if (q := PlannerSpec.parse(p).smart_params()) is not None},
           # the station's planning defaults; each workload's crate and margin are in "settings", the grid in
           # "resolution_mm"
           "planning_defaults": dataclasses.asdict(StationConfig().planning),
           "workloads": summary, "containers_raw": results}
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    print(header_line(args.set, args.sensing, args.knowledge, args.seed, args.resolution_mm) + "\n")
    print(markdown(summary, settings, baseline))
    print(machine_line(out["machine"], out["jobs"], args.ray_address, wall))
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
