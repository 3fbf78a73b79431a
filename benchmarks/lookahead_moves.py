"""How often the lookahead moves an item off the greedy's choice (an analysis, not the benchmark).

Packs each workload's containers with one planner (default ``smart:order``) in this process and
counts its lookahead decisions (``smartpack.planning.lookahead.choose_by_rollouts`` with at least two
distinct candidates): how many there were, how many took another candidate than the greedy's, and in
how many every candidate's rollouts packed the same volume in every future (nothing to tell them
apart). The counts come from a wrapper around ``lookahead.better_than_greedy``; the decisions are
the planner's own.

    .venv/bin/python benchmarks/lookahead_moves.py --set tuning --containers 2
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

import numpy as np

from smartpack.cli import run_script
from smartpack.planning import lookahead
from smartpack.sim.assortments import SETS, workload_set
from smartpack.sim.sweep import KNOWLEDGE, PlannerSpec, Task, run_task


def count_moves(tasks: list[Task]) -> dict[str, Counter]:
    """Per workload name: ``decisions`` (lookahead comparisons), ``moved`` (another candidate than the
    greedy's taken), ``alike`` (every candidate packed the same in every future), ``items`` (placed)."""
    counts: dict[str, Counter] = {}
    current: Counter = Counter()
    choose = lookahead.better_than_greedy

    def counting(values: np.ndarray, *args, **kwargs) -> int:
        k = choose(values, *args, **kwargs)
        current.update(decisions=1, moved=int(k != 0), alike=int(np.all(values == values[:1])))
        return k

    lookahead.better_than_greedy = counting
    try:
        for task in tasks:
            current = counts.setdefault(task.workload.name, Counter())
            r = run_task(task)
            current.update(items=sum(p["items_placed"] for p in r["planners"].values()))
    finally:
        lookahead.better_than_greedy = choose
    return counts


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", choices=SETS, default="tuning")
    parser.add_argument("--workloads", default=None, help="comma-separated names: only these of the set")
    parser.add_argument("--planner", default="smart:order", help="one planner spec (default smart:order)")
    parser.add_argument("--knowledge", choices=KNOWLEDGE, default="assortment",
                        help="what the planner is told unless its name says (default assortment)")
    parser.add_argument("--containers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        PlannerSpec.parse(args.planner)
        workloads = workload_set(args.set)
    except ValueError as e:
        print(f"lookahead_moves: {e}", file=sys.stderr)
        return 2
    if args.workloads:
        wanted = args.workloads.split(",")
        unknown = sorted(set(wanted) - {w.name for w in workloads})
        if unknown:
            print(f"lookahead_moves: no workload {', '.join(unknown)} in set {args.set}", file=sys.stderr)
            return 2
        workloads = [w for w in workloads if w.name in wanted]
    if args.containers < 1:
        print("lookahead_moves: --containers must be at least 1", file=sys.stderr)
        return 2
    tasks = [Task(w, c, (args.planner,), knowledge=args.knowledge, seed=args.seed)
             for w in workloads for c in range(args.containers)]
    counts = count_moves(tasks)
    print("| workload | items placed | lookahead decisions | moved off the greedy's choice | all candidates alike |")
    print("|---|---|---|---|---|")
    total: Counter = Counter()
    for name, c in counts.items():
        total.update(c)
        print(f"| {name} | {c['items']} | {c['decisions']} | {c['moved']} | {c['alike']} |")
    print(f"| all | {total['items']} | {total['decisions']} | {total['moved']} | {total['alike']} |")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
