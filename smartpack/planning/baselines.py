"""Baseline planners on the same height map: deepest-bottom-left and height-map minimisation."""

from __future__ import annotations

import time

import numpy as np

from smartpack.heightmap import HeightMap
from smartpack.planning.cost import Item, Placement, orientations, quantise_up, window_sum


def _pick(hm: HeightMap, item: Item, config, score_fn, name: str) -> Placement:
    t0 = time.perf_counter()
    best = None
    for o in orientations(hm, item, config.margin_m, config.yaws):
        if o.M.size == 0:
            continue
        feasible = o.M + item.d_m <= hm.H_max_m + 1e-9
        if not feasible.any():
            continue
        xs, ys = o.centres(hm, config.margin_m)
        score = np.where(feasible, score_fn(o, xs, ys), np.inf)
        i, j = np.unravel_index(int(np.argmin(score)), score.shape)
        if best is None or score[i, j] < best[0]:
            best = (float(score[i, j]), o, float(xs[j]), float(ys[i]), float(o.M[i, j]))
    dt = time.perf_counter() - t0
    if best is None:
        return Placement(reason="no feasible placement: the item fits nowhere under H_max",
                         w_m=item.w_m, h_m=item.h_m, d_m=item.d_m, decision_s=dt, planner=name)
    score, o, x, y, h = best
    return Placement(x, y, o.yaw_rad, h, score, item.w_m, item.h_m, item.d_m, "", dt, name)


def plan_dbl(hm: HeightMap, item: Item, config, rng=None) -> Placement:
    """Deepest-bottom-left: the lowest rest height (to the h quantum), then the smallest x, then y."""
    L, W, _ = hm.container_size_m

    def score(o, xs, ys):
        z = quantise_up(o.M, config.h_quantum_m)
        return z * 1e6 + xs[None, :] / L * 1e3 + ys[:, None] / W

    return _pick(hm, item, config, score, "dbl")


def plan_hm(hm: HeightMap, item: Item, config, rng=None) -> Placement:
    """Height-map minimisation (Wang & Hauser 2019): the smallest growth of the height map's volume.

    The growth is ``(M + d) * A - sum(heights under the footprint)``; ties go bottom-left.
    """
    L, W, _ = hm.container_size_m
    cell = hm.resolution_m ** 2

    def score(o, xs, ys):
        S = window_sum(hm.heights_m, o.kx, o.ky)
        growth = ((o.M + item.d_m) * o.kx * o.ky - S) * cell  # m^3
        return np.round(growth * 1e6) + (xs[None, :] / L + ys[:, None] / W) * 1e-3

    return _pick(hm, item, config, score, "hm")
