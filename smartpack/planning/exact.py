"""The global minimum of eq. (1) by exhaustive search over the grid and the yaws."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from smartpack.domain import INFEASIBLE_COST, Item, Placement
from smartpack.heightmap import HeightMap
from smartpack.planning.cost import (
    Eq1,
    eq1_cost,
    orientations,
    quantise_up,
    segments,
)


def eq1_from_config(config) -> Eq1:
    """eq. (1) parameters of a ``PlanningConfig``."""
    return Eq1(k1=config.k1, k2=config.k2, h_quantum_m=config.h_quantum_m, walls=config.eq1_walls == "corner")


def plan_exact(hm: HeightMap, item: Item, config, rng=None, goods=()) -> Placement:
    """Every window of every yaw: the lowest feasible quantised h_thres and eq. (1) at once.

    ``M`` (the sliding-window maximum) gives the lowest feasible h_thres at every position; the
    quantised value is the smallest multiple of the quantum at or above it. Among positions with
    ``h_thres + d <= H_max`` the smallest eq. (1) cost wins (ties: the first in row-major order).
    """
    t0 = time.perf_counter()
    eq = eq1_from_config(config)
    segs = segments(hm, eq.segment_min_m)
    best = None
    for o in orientations(hm, item, config.margin_m, config.yaws):
        if o.M.size == 0:
            continue
        h = quantise_up(o.M, eq.h_quantum_m)
        feasible = h + item.d_m <= hm.H_max_m + 1e-9
        if not feasible.any():
            continue
        xs, ys = o.centres(hm, config.margin_m)
        cost = np.where(feasible, eq1_cost(h, xs[None, :], ys[:, None], segs, eq), np.inf)
        i, j = np.unravel_index(int(np.argmin(cost)), cost.shape)
        if best is None or cost[i, j] < best[0]:
            best = (float(cost[i, j]), o, float(xs[j]), float(ys[i]), float(h[i, j]))
    dt = time.perf_counter() - t0
    if best is None:
        p = Placement.none("no feasible placement: the item fits nowhere under H_max", item, "exact")
        return replace(p, decision_s=dt)
    cost, o, x, y, h = best
    return Placement(x, y, o.yaw_rad, h, cost, item.w_m, item.h_m, item.d_m, "", dt, "exact")


__all__ = ["plan_exact", "eq1_from_config", "INFEASIBLE_COST"]
