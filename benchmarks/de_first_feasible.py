"""When does `de` (with constraint handling) first hold a feasible candidate? Sets GIVE_UP_GENERATIONS.

Packs catalog containers with `de` as the catalog benchmark does (exact height map) and notes, for
every DE run, the generation whose population first held a feasible candidate (SciPy's callback
sees infeasible members with an infinite energy), and whether the decision was its container's
last (the item that closed it).

    .venv/bin/python benchmarks/de_first_feasible.py --containers 5 --seed 7
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

import smartpack.planning.de as de
from smartpack.items import catalog_stream
from smartpack.sim.packing import pack_container, station_for
from smartpack.sim.world import SimulatedOperator
from smartpack.station import StationConfig


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--containers", type=int, default=5)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args(argv)
    runs: list[tuple[int, int | None]] = []  # (decision, first feasible generation or None)
    decision = [0]
    real = de.differential_evolution

    def noting(*a, **k):
        first = [None]
        give_up = k["callback"]

        def callback(intermediate_result):
            if first[0] is None and np.isfinite(intermediate_result.population_energies).any():
                first[0] = intermediate_result.nit
            return give_up(intermediate_result)

        res = real(*a, **{**k, "callback": callback})
        runs.append((decision[0], first[0]))
        return res

    de.differential_evolution = noting
    real_plan = de.plan_de

    def counting(*a, **k):
        decision[0] += 1
        return real_plan(*a, **k)

    from smartpack.planning import PLANNERS

    PLANNERS["de"] = counting
    config = station_for(StationConfig(), (0.6, 0.4, 0.3), margin_m=0.005)
    last = set()
    for c, ss in enumerate(np.random.SeedSequence([args.seed, 0]).spawn(args.containers)):
        items_ss, run_ss = ss.spawn(2)
        items = catalog_stream(np.random.default_rng(items_ss), config.container.inner_size_m)
        pack_container(items, config, "de", operator=SimulatedOperator(0.003, math.radians(3.0)), sensing="ideal",
                       rng=np.random.default_rng(run_ss), seq=str(c))
        last.add(decision[0])
    found = np.array([g for _, g in runs if g is not None])
    none = [d for d, g in runs if g is None]
    print(f"{len(runs)} DE runs in {decision[0]} decisions, {args.containers} containers (seed {args.seed})")
    if found.size:
        print(f"first feasible generation, runs that found one ({found.size}): "
              f"median {np.median(found):g}, 90% {np.percentile(found, 90):g}, 99% {np.percentile(found, 99):g}, "
              f"max {found.max()}; in generation 1: {np.mean(found == 1):.0%}")
    print(f"runs with no feasible candidate: {len(none)}, in {len(set(none))} decisions, "
          f"{len(set(none) & last)} of them a container's last")
    return 0


if __name__ == "__main__":
    sys.exit(main())
