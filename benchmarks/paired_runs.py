"""Two ``bench_generalise.py`` runs of the same containers, paired: what a change of the code costs or gains.

Both runs must hold the same workloads, containers and seed (``--set``, ``--containers``, ``--seed``,
``--sensing``), made with two versions of the code (e.g. a scratch clone run with its own
``PYTHONPATH``). Per workload and over all containers: each run's mean occupancy of ``--planner``
and B minus A in points with its paired 95% t-interval (``smartpack.sim.compare.paired_difference``).

    .venv/bin/python benchmarks/paired_runs.py A.json B.json --planner smart:none

``--across-sensing`` pairs an exact-map run with a rendered one of the same seed (the same items and
placement-error draws; what the camera costs), ``--containers N`` the first N containers of each workload
(runs of different lengths). ``--planner-b`` takes B's planner under another name: a planner of a new
run against a stored run's baseline on the same containers (``--planner de --planner-b smart:none``).
``--families`` adds a row per family of generated assortments (``tune-1002-few-large``: few-large),
their containers pooled.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from smartpack.cli import run_script
from smartpack.sim.compare import paired_difference


def paired_table(a: dict, b: dict, planner: str, across_sensing: bool = False,
                 containers: int | None = None, planner_b: str | None = None, families: bool = False) -> list[str]:
    """Markdown rows: workload, containers, A %, B %, B - A points [95% CI]; the last row over all.

    ``across_sensing``: the runs may differ in sensing; ``containers``: only the first this many of each;
    ``planner_b``: B's planner, if not ``planner``; ``families``: before the last row, one per family of
    generated assortments (the name's part after ``set-seed-``), pooled. ValueError says why two runs do not pair."""
    planner_b = planner if planner_b is None else planner_b
    if not all(isinstance(r, dict) and isinstance(r.get("workloads"), dict) and r["workloads"] for r in (a, b)):
        raise ValueError("not a bench_generalise.py run with containers (no workloads)")
    if a.get("seed") != b.get("seed") or set(a["workloads"]) != set(b["workloads"]):
        raise ValueError("the two runs hold different containers (workloads or seed differ)")
    if not across_sensing and a.get("sensing") != b.get("sensing"):
        raise ValueError(f"the runs' sensing differs ({a.get('sensing')} against {b.get('sensing')}): "
                         "--across-sensing pairs them")
    rows = ["| workload | containers | A | B | B - A, points [95% CI] |", "|---|---|---|---|---|"]
    all_a, all_b = [], []
    by_family: dict[str, tuple[list[float], list[float]]] = {}

    def row(name: str, x: list[float], y: list[float]) -> str:
        d = paired_difference(100 * np.asarray(y), 100 * np.asarray(x))
        return (f"| {name} | {len(x)} | {100 * np.mean(x):.1f} | {100 * np.mean(y):.1f} | "
                f"{d.mean:+.1f} [{d.low:+.1f}, {d.high:+.1f}] |")

    for w in a["workloads"]:
        try:
            x = a["workloads"][w]["planners"][planner]["occupancy_per_container"]
            y = b["workloads"][w]["planners"][planner_b]["occupancy_per_container"]
        except KeyError:
            which = repr(planner) if planner_b == planner else f"{planner!r} in A or {planner_b!r} in B"
            raise ValueError(f"{w}: planner {which} is not in both runs") from None
        except (TypeError, IndexError):
            raise ValueError(f"{w}: not a bench_generalise.py workload") from None
        if not (isinstance(x, list) and isinstance(y, list)) or not x or not y:
            raise ValueError(f"{w}: no containers")
        if containers is not None:
            if min(len(x), len(y)) < containers:
                raise ValueError(f"{w}: --containers {containers}, but a run holds {min(len(x), len(y))}")
            x, y = x[:containers], y[:containers]
        if len(x) != len(y):
            raise ValueError(f"{w}: {len(x)} containers against {len(y)} (--containers N pairs the first N)")
        rows.append(row(w, x, y))
        all_a += x
        all_b += y
        parts = w.split("-", 2)
        if len(parts) == 3 and parts[1].isdigit():
            fa, fb = by_family.setdefault(parts[2], ([], []))
            fa += x
            fb += y
    if families:
        if not by_family:
            raise ValueError("--families: the runs hold no generated assortments (set-seed-family)")
        rows += [row(f"family {f}", fa, fb) for f, (fa, fb) in by_family.items()]
    rows.append(row("all", all_a, all_b))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs=2, type=Path, metavar="RUN.json", help="A.json and B.json: B - A is reported")
    parser.add_argument("--planner", default="smart:none")
    parser.add_argument("--planner-b", help="B's planner, if not --planner's")
    parser.add_argument("--families", action="store_true", help="a row per family of generated assortments, pooled")
    parser.add_argument("--across-sensing", action="store_true",
                        help="pair runs of the same seed whose sensing differs (exact map against rendered)")
    parser.add_argument("--containers", type=int, default=None, help="pair the first N containers of each workload")
    args = parser.parse_args(argv)
    if args.containers is not None and args.containers < 1:
        print("paired_runs: --containers must be at least 1", file=sys.stderr)
        return 2
    try:
        a, b = (json.loads(p.read_text()) for p in args.runs)
        rows = paired_table(a, b, args.planner, args.across_sensing, args.containers, args.planner_b,
                            args.families)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        print(f"paired_runs: {exc}", file=sys.stderr)
        return 2
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
