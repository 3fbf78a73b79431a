"""Baseline planners on the same height map: deepest-bottom-left and height-map minimisation.

Both take the best position by their own rule among those where the item rests stably (the
support check of ``support.py``, the same one ``smart`` uses), as in Wang & Hauser (2019), whose
pipeline only accepts placements that keep the pile stable. The ``-nosupport`` variants skip
the check: they show what the rule alone packs, and they place items that would tip.
"""

from __future__ import annotations

import time

import numpy as np

from smartpack.domain import Item, Placement
from smartpack.heightmap import HeightMap
from smartpack.planning.cost import orientations, quantise_up, window_sum
from smartpack.planning.support import SupportRule, first_stable, inner_offsets, padded_heights


def _pick(hm: HeightMap, item: Item, config, score_fn, name: str, support: bool) -> Placement:
    """The lowest ``score_fn`` over every feasible window of both yaws (stable ones when ``support``)."""
    t0 = time.perf_counter()
    best = None
    padded = padded_heights(hm.heights_m) if support else None
    for o in orientations(hm, item, config.margin_m, config.yaws):
        if o.M.size == 0:
            continue
        feasible = o.M + item.d_m <= hm.H_max_m + 1e-9
        if not feasible.any():
            continue
        xs, ys = o.centres(hm, config.margin_m)
        score = score_fn(o, xs, ys)
        if support:
            ii, jj = np.nonzero(feasible)
            mx, my = inner_offsets(o, config.margin_m, hm.resolution_m)
            k = first_stable(padded, o, ii, jj, o.M[ii, jj], score[ii, jj], mx, my, SupportRule(), hm.resolution_m)
            if k is None:
                continue
            i, j = int(ii[k]), int(jj[k])
        else:
            score = np.where(feasible, score, np.inf)
            i, j = np.unravel_index(int(np.argmin(score)), score.shape)
        if best is None or score[i, j] < best[0]:
            best = (float(score[i, j]), o, float(xs[j]), float(ys[i]), float(o.M[i, j]))
    dt = time.perf_counter() - t0
    if best is None:
        where = "no stable position under H_max" if support else "the item fits nowhere under H_max"
        return Placement(reason=f"no feasible placement: {where}",
                         w_m=item.w_m, h_m=item.h_m, d_m=item.d_m, decision_s=dt, planner=name)
    score, o, x, y, h = best
    return Placement(x, y, o.yaw_rad, h, score, item.w_m, item.h_m, item.d_m, "", dt, name)


def _dbl_score(hm: HeightMap, config):
    L, W, _ = hm.container_size_m

    def score(o, xs, ys):
        z = quantise_up(o.M, config.h_quantum_m)
        return z * 1e6 + xs[None, :] / L * 1e3 + ys[:, None] / W

    return score


def _hm_score(hm: HeightMap, item: Item):
    L, W, _ = hm.container_size_m
    cell = hm.resolution_m ** 2

    def score(o, xs, ys):
        S = window_sum(hm.heights_m, o.kx, o.ky)
        growth = ((o.M + item.d_m) * o.kx * o.ky - S) * cell  # m^3
        return np.round(growth * 1e6) + (xs[None, :] / L + ys[:, None] / W) * 1e-3

    return score


def plan_dbl(hm: HeightMap, item: Item, config, rng=None, goods=()) -> Placement:
    """Deepest-bottom-left: the lowest rest height (to the h quantum), then the smallest x, then y; stable only."""
    return _pick(hm, item, config, _dbl_score(hm, config), "dbl", support=True)


def plan_hm(hm: HeightMap, item: Item, config, rng=None, goods=()) -> Placement:
    """Height-map minimisation (Wang & Hauser 2019): the smallest growth of the height map's volume; stable only.

    The growth is ``(M + d) * A - sum(heights under the footprint)``; ties go bottom-left.
    """
    return _pick(hm, item, config, _hm_score(hm, item), "hm", support=True)


def plan_dbl_nosupport(hm: HeightMap, item: Item, config, rng=None, goods=()) -> Placement:
    """``dbl`` without the support check."""
    return _pick(hm, item, config, _dbl_score(hm, config), "dbl-nosupport", support=False)


def plan_hm_nosupport(hm: HeightMap, item: Item, config, rng=None, goods=()) -> Placement:
    """``hm`` without the support check."""
    return _pick(hm, item, config, _hm_score(hm, item), "hm-nosupport", support=False)
