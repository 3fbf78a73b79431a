"""The project's planner: exhaustive search with a support check and packing-quality terms.

Every window of both yaws (0 and 90 deg in the container) is a position; the item rests at the
window maximum ``M`` (the lowest height its footprint, grown by the margin, clears). Positions
that could slide toward -x/+x and -y/+y without dropping are dominated by the position they
slide to, so only positions blocked on an x side and on a y side (by a wall or something higher)
are scored. The score (lower is better) prefers, in order of weight: a low top, little empty
volume trapped under the item, a large share of the item's side area against walls or
neighbours, tops level with the neighbours, and one corner of the container. A position is kept
only when the item rests stably: its centre lies at least ``hull_margin_m`` inside the convex
hull of the cells that support it (within ``support_tol_m`` of its rest height). Support in all
four quadrants of the footprint guarantees that and needs no hull; the others are tested
exactly, best score first. Decisions take a few milliseconds at 2 mm cells on a 600 x 400 crate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from smartpack.heightmap import HeightMap
from smartpack.planning.cost import Item, Placement, orientations, window_sum


@dataclass(frozen=True)
class SmartParams:
    """Weights and tolerances of the smart planner; defaults say where they come from."""

    w_top: float = 1.0  # the item's top height / H_max: pack low first (paper criterion 1)
    w_waste: float = 2.0  # mean empty gap under the item / H_max (ARCHITECTURE.md, planning notes)
    w_contact: float = 1.0  # share of side area against walls or neighbours (planning notes)
    w_level: float = 0.5  # share of the border whose height matches the item's top (planning notes)
    w_corner: float = 0.05  # (x + y) / (L + W): a mild preference for the origin corner (planning notes)
    justify_tol_m: float = 0.003  # a side is blocked when the neighbour window is this much higher
    support_tol_m: float = 0.010  # a cell supports the item when this close below its rest height
    quadrant_min: float = 0.05  # share of a footprint quadrant that must be supported
    level_tol_m: float = 0.005  # a neighbour cell is level with the item's top within this
    batch: int = 128  # candidates scored in full at a time, best cheap score first
    hull_margin_m: float = 0.005  # the centre must lie this far inside the support's convex hull
    hull_tests: int = 64  # exact hull tests per batch at most (quadrant support needs none)
    top_k: int = 8  # stable positions kept per orientation


_WALL_M = 10.0  # height standing in for the walls around the grid
_LEVEL_M = 0.004  # rest heights this close share one support test


def _rect(S: np.ndarray, i0, j0, i1, j1) -> np.ndarray:
    """Sums of rectangles [i0, i1) x [j0, j1) from an integral image (vectorised)."""
    return S[i1, j1] - S[i0, j1] - S[i1, j0] + S[i0, j0]


def plan_smart(
    hm: HeightMap, item: Item, config, rng=None, params: SmartParams | None = None
) -> Placement:
    """Plan one item (see the module docstring)."""
    t0 = time.perf_counter()
    P = params or SmartParams()
    r = hm.resolution_m
    L, W, H = hm.container_size_m
    heights = hm.heights_m
    padded = np.pad(heights, 1, constant_values=_WALL_M)
    ranked: list[tuple] = []
    for o in orientations(hm, item, config.margin_m, config.yaws):
        M = o.M
        if M.size == 0:
            continue
        feasible = M + item.d_m <= H + 1e-9
        if not feasible.any():
            continue
        Mp = np.pad(M, 1, constant_values=_WALL_M)
        top = M + P.justify_tol_m
        jx = (Mp[1:-1, :-2] > top) | (Mp[1:-1, 2:] > top)
        jy = (Mp[:-2, 1:-1] > top) | (Mp[2:, 1:-1] > top)
        cand = feasible & jx & jy
        if not cand.any():
            cand = feasible
        ii, jj = np.nonzero(cand)
        xs, ys = o.centres(hm, config.margin_m)
        x, y, ell = xs[jj], ys[ii], M[ii, jj].astype(np.float64)
        # Inner footprint (the item without its margin) in cells, relative to the window.
        mx = min(int(round(config.margin_m / r)), (o.kx - 1) // 2)
        my = min(int(round(config.margin_m / r)), (o.ky - 1) // 2)
        ax, ay = o.kx - 2 * mx, o.ky - 2 * my
        S = window_sum(heights, ax, ay)
        gap = ell - S[ii + my, jj + mx] / (ax * ay)
        corner = (x + y) / (L + W)
        cheap = P.w_top * (ell + item.d_m) / H + P.w_waste * gap / H + P.w_corner * corner
        order = np.argsort(cheap, kind="stable")
        for start in range(0, len(order), P.batch):
            sel = order[start : start + P.batch]
            score = _score_batch(padded, o, item, P, ii[sel], jj[sel], ell[sel], cheap[sel], mx, my, r)
            if np.isfinite(score).any():
                for k in np.argsort(score)[: P.top_k]:
                    if np.isfinite(score[k]):
                        ranked.append((float(score[k]), o, float(x[sel][k]), float(y[sel][k]), float(ell[sel][k])))
                break
    best = min(ranked, key=lambda c: c[0]) if ranked else None
    dt = time.perf_counter() - t0
    if best is None:
        return Placement(
            reason="no feasible placement: no stable position under H_max",
            w_m=item.w_m, h_m=item.h_m, d_m=item.d_m, decision_s=dt, planner="smart",
        )
    score, o, x, y, ell = best
    return Placement(x, y, o.yaw_rad, ell, score, item.w_m, item.h_m, item.d_m, "", dt, "smart")


def _score_batch(padded, o, item, P: SmartParams, ii, jj, ell, cheap, mx, my, res_m: float) -> np.ndarray:
    """Full scores of a batch of positions; inf where the item would not rest stably."""
    kx, ky = o.kx, o.ky
    d = item.d_m
    # Padded coordinates: window (i, j) starts at padded (i + 1, j + 1).
    I0, J0 = ii + 1, jj + 1
    quads = np.zeros(len(ii), bool)
    levels = np.floor(ell / _LEVEL_M).astype(np.int64)
    for lv in np.unique(levels):
        g = np.nonzero(levels == lv)[0]
        e = float(ell[g].min())  # the lowest rest height of the group: the strictest support test
        sup = cv2.integral((padded >= e - P.support_tol_m).astype(np.uint8))
        qi0, qj0 = I0[g] + my, J0[g] + mx
        qi1, qj1 = I0[g] + ky - my, J0[g] + kx - mx
        ci, cj = (qi0 + qi1) // 2, (qj0 + qj1) // 2
        ci_hi, cj_hi = (qi0 + qi1 + 1) // 2, (qj0 + qj1 + 1) // 2  # odd sides share the centre line
        ok = np.ones(len(g), bool)
        for a0, a1 in ((qi0, ci_hi), (ci, qi1)):
            for b0, b1 in ((qj0, cj_hi), (cj, qj1)):
                area = (a1 - a0) * (b1 - b0)
                ok &= _rect(sup, a0, b0, a1, b1) >= np.maximum(P.quadrant_min * area, 1)
        quads[g] = ok
    e = ell[:, None]
    ar_y, ar_x = np.arange(ky), np.arange(kx)
    # Border cells one cell outside the window: left and right columns, bottom and top rows.
    border = np.concatenate([
        padded[I0[:, None] + ar_y, (J0 - 1)[:, None]],
        padded[I0[:, None] + ar_y, (J0 + kx)[:, None]],
        padded[(I0 - 1)[:, None], J0[:, None] + ar_x],
        padded[(I0 + ky)[:, None], J0[:, None] + ar_x],
    ], axis=1)
    contact = np.clip((border - e) / d, 0.0, 1.0).mean(axis=1)
    level = (np.abs(border - (e + d)) <= P.level_tol_m).mean(axis=1)
    score = cheap - P.w_contact * contact - P.w_level * level
    # Support in all four quadrants puts the centre inside the support's convex hull; the others
    # get the exact test, best score first, until enough stable positions are found.
    accepted, tested = 0, 0
    for k in np.argsort(score, kind="stable"):
        if accepted >= P.top_k:
            score[k] = np.inf
            continue
        if quads[k]:
            accepted += 1
            continue
        if tested >= P.hull_tests:
            score[k] = np.inf
            continue
        tested += 1
        win = padded[I0[k] + my : I0[k] + ky - my, J0[k] + mx : J0[k] + kx - mx] >= ell[k] - P.support_tol_m
        if _centre_supported(win, P.hull_margin_m / res_m):
            accepted += 1
        else:
            score[k] = np.inf
    return score


def _centre_supported(support: np.ndarray, margin_cells: float) -> bool:
    """True when the window's centre lies inside the convex hull of the supported cells by ``margin_cells``.

    Cell (row i, col j) is the square [j, j + 1) x [i, i + 1); the hull of the supported squares
    is the hull of each row's outermost squares' corners.
    """
    rows, cols = support.shape
    any_row = support.any(axis=1)
    if not any_row.any():
        return False
    i = np.nonzero(any_row)[0]
    left = np.argmax(support[i], axis=1)
    right = cols - np.argmax(support[i, ::-1], axis=1)
    pts = np.concatenate([
        np.column_stack([left, i]), np.column_stack([left, i + 1]),
        np.column_stack([right, i]), np.column_stack([right, i + 1]),
    ]).astype(np.float32)
    hull = cv2.convexHull(pts)
    if len(hull) < 3:
        return False
    return cv2.pointPolygonTest(hull, (cols / 2.0, rows / 2.0), True) >= margin_cells
