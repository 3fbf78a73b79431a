"""When does `de` first hold a feasible candidate, and how often does it give up wrongly?

Packs catalog containers with `de` as the catalog benchmark does (exact height map) and notes, for
every DE run, the generation whose population first held a feasible candidate (SciPy's callback
sees infeasible members with an infinite energy; this set GIVE_UP_GENERATIONS), whether the
decision was its container's last (the item that closed it), and, for every decision where `de`
found no placement, whether `exact` finds one on the same height map (then DE gave up wrongly and
closed the container early). ``--constraint penalty`` runs DE without constraint handling;
``--give-up 1000`` lets every run go on to SciPy's maxiter.

    .venv/bin/python benchmarks/de_first_feasible.py --containers 20 --seed 7
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

import numpy as np

import smartpack.planning.de as de
from smartpack.cli import run_script
from smartpack.items import catalog_stream
from smartpack.planning import PLANNERS
from smartpack.planning.exact import plan_exact
from smartpack.sim.packing import pack_container, station_for
from smartpack.sim.world import SimulatedOperator
from smartpack.station import StationConfig


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--containers", type=int, default=5)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--constraint", choices=("lampinen", "penalty"), default="lampinen")
    parser.add_argument("--give-up", type=int, default=de.GIVE_UP_GENERATIONS,
                        help="generations without a feasible candidate before a run gives up (SciPy's maxiter: 1000)")
    args = parser.parse_args(argv)
    de.GIVE_UP_GENERATIONS = args.give_up
    runs: list[tuple[int, int | None]] = []  # (decision, first feasible generation or None)
    decision = [0]
    gave_up, wrongly = [0], [0]
    real = de.differential_evolution

    def noting(*a, **k):
        first = [None]
        give_up = k["callback"] or (lambda intermediate_result: None)

        def callback(intermediate_result):
            if first[0] is None and np.isfinite(intermediate_result.population_energies).any():
                first[0] = intermediate_result.nit
            return give_up(intermediate_result)

        res = real(*a, **{**k, "callback": callback})
        runs.append((decision[0], first[0]))
        return res

    de.differential_evolution = noting
    real_plan = de.plan_de

    def counting(hm, item, config, rng=None, goods=()):
        decision[0] += 1
        p = real_plan(hm, item, config, rng=rng, goods=goods)
        if not p:
            gave_up[0] += 1
            wrongly[0] += bool(plan_exact(hm, item, config))
        return p

    PLANNERS["de"] = counting
    config = station_for(StationConfig(), (0.6, 0.4, 0.3), margin_m=0.005)
    config = dataclasses.replace(config, planning=dataclasses.replace(config.planning, de_constraint=args.constraint))
    last = set()
    for c, ss in enumerate(np.random.SeedSequence([args.seed, 0]).spawn(args.containers)):
        items_ss, run_ss = ss.spawn(2)
        items = catalog_stream(np.random.default_rng(items_ss), config.container.inner_size_m)
        pack_container(items, config, "de", operator=SimulatedOperator(0.003, math.radians(3.0)), sensing="ideal",
                       rng=np.random.default_rng(run_ss), seq=str(c))
        last.add(decision[0])
    found = np.array([g for _, g in runs if g is not None])
    none = [d for d, g in runs if g is None]
    print(f"{len(runs)} DE runs in {decision[0]} decisions, {args.containers} containers (seed {args.seed}), "
          f"{args.constraint}, giving up after {args.give_up} generations")
    if found.size and args.constraint == "lampinen":  # with the penalty alone every energy is finite
        print(f"first feasible generation, runs that found one ({found.size}): "
              f"median {np.median(found):g}, 90% {np.percentile(found, 90):g}, 99% {np.percentile(found, 99):g}, "
              f"max {found.max()}; in generation 1: {np.mean(found == 1):.0%}")
        print(f"runs with no feasible candidate: {len(none)}, in {len(set(none))} decisions, "
              f"{len(set(none) & last)} of them a container's last")
    print(f"decisions without a placement: {gave_up[0]}; exact finds one in {wrongly[0]} of them")
    return 0


if __name__ == "__main__":
    sys.exit(run_script(main))
