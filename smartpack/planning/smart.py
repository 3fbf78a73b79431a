"""The project's planner: exhaustive search with a support check and packing-quality terms.

Every window of both yaws (0 and 90 deg in the container) is a position; the item rests at the
window maximum ``M`` (the lowest height its footprint, grown by the margin, clears). Positions
that could slide toward -x/+x and -y/+y without dropping are dominated by the position they
slide to, so only positions blocked on an x side and on a y side (by a wall or something higher)
are scored. The score (lower is better) prefers, in order of weight: a low top, little empty
volume trapped under the item, a large share of the item's side area against walls or
neighbours, tops level with the neighbours, and one corner of the container. Given the
station's goods (the assortment that may arrive later), it also keeps room for the most demanding
of them: the tallest and the largest footprints (``demanding_goods``), whose remaining positions a
placement should not take away. A position is kept only when the item rests stably
(``support.py``, the check ``dbl`` and ``hm`` share): its centre lies inside the convex hull of
the cells that support it, tested best score first. Decisions take a few milliseconds at 2 mm
cells on a 600 x 400 crate.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import islice

import numpy as np

from smartpack.domain import Item, Placement
from smartpack.heightmap import HeightMap
from smartpack.planning.cost import (
    footprints,
    integral,
    orientations,
    range_sum,
    rect_sum,
    window_sum,
)
from smartpack.planning.support import (
    WALL_M,
    SupportRule,
    inner_offsets,
    padded_heights,
    rests_stably,
)


@dataclass(frozen=True)
class SmartParams:
    """Weights and tolerances of the smart planner; defaults say where they come from."""

    # The weights were chosen by a random search on both benchmark workloads with seeds other than
    # the benchmark's (docs/planning.md, "smart").
    w_top: float = 0.3  # the item's top height / H_max: pack low first (paper criterion 1)
    w_waste: float = 1.0  # mean empty gap under the item / H_max (docs/architecture.md, planning notes)
    w_contact: float = 0.5  # share of side area against walls or neighbours (planning notes)
    w_level: float = 0.25  # share of the border whose height matches the item's top (planning notes)
    w_corner: float = 0.3  # (x + y) / (L + W): a preference for the origin corner (planning notes)
    # Share of the demanding goods' remaining positions that the placement takes away, averaged
    # over the goods and their yaws; chosen on seeds other than the benchmark's (docs/planning.md,
    # "smart").
    w_room: float = 10.0
    demanding: int = 2  # goods kept room for: this many tallest and this many largest footprints
    justify_tol_m: float = 0.003  # a side is blocked when the neighbour window is this much higher
    level_tol_m: float = 0.005  # a neighbour cell is level with the item's top within this
    batch: int = 128  # candidates scored in full at a time, best cheap score first
    hull_tests: int = 64  # exact hull tests per batch at most (quadrant support needs none)
    top_k: int = 8  # stable positions kept per orientation
    support: SupportRule = SupportRule()  # when the item rests stably (support.py)


def demanding_goods(goods: Sequence[Item], n: int = 2, fits: Callable[[Item], bool] = lambda good: True) -> list[Item]:
    """The ``n`` tallest goods and the ``n`` with the largest footprints among those that ``fits``,
    each shape once.

    Ties go to the larger footprint (tallest) or the taller good (largest footprint). A good that
    does not fit hands its place to the next one in its ranking.
    """
    shapes: dict[tuple[float, float, float], Item] = {}
    for g in goods:
        shapes.setdefault((g.w_m, g.h_m, g.d_m), g)  # the first good of each shape names it
    tallest = sorted(shapes, key=lambda s: (s[2], s[0] * s[1]), reverse=True)
    largest = sorted(shapes, key=lambda s: (s[0] * s[1], s[2]), reverse=True)
    # islice: fits is asked only until n goods of a ranking fit (it may cost an image pass each).
    chosen = [s for ranking in (tallest, largest) for s in islice((s for s in ranking if fits(shapes[s])), n)]
    return [shapes[s] for s in dict.fromkeys(chosen)]


@dataclass(frozen=True)
class _RoomFor:
    """Where one demanding good (at one yaw) still fits: its feasible windows, and their integral."""

    kx: int
    ky: int
    d_m: float
    fits_integral: np.ndarray
    """(rows - ky + 2, cols - kx + 2) integral image of the feasible windows (1 where it fits)."""
    total: float
    """Feasible windows in all."""


def _room_for(hm: HeightMap, goods: Sequence[Item], margin_m: float, yaws: str, per_ranking: int) -> list[_RoomFor]:
    """Where the demanding goods (``demanding_goods(goods, per_ranking)`` among those that still
    fit somewhere) fit under H_max on ``hm``: one entry per good and yaw that fits."""
    lowest_m = float(hm.heights_m.min())  # a HeightMap is never empty
    too_high: dict[float, np.ndarray] = {}  # per height of good: the cells it cannot stand over
    cache: dict[tuple[float, float, float], list[_RoomFor]] = {}

    def entries(good: Item) -> list[_RoomFor]:
        key = (good.w_m, good.h_m, good.d_m)
        if key not in cache:
            if lowest_m + good.d_m > hm.H_max_m + 1e-9:  # too tall for the lowest cell: no image pass
                cache[key] = []
            else:
                if good.d_m not in too_high:
                    too_high[good.d_m] = hm.heights_m + good.d_m > hm.H_max_m + 1e-9
                cache[key] = _fitting_windows(too_high[good.d_m], good, margin_m, hm.resolution_m, yaws)
        return cache[key]

    chosen = demanding_goods(goods, per_ranking, fits=lambda good: bool(entries(good)))
    return [e for good in chosen for e in entries(good)]


def _fitting_windows(
    too_high: np.ndarray, good: Item, margin_m: float, resolution_m: float, yaws: str
) -> list[_RoomFor]:
    """The windows where ``good`` fits, given ``too_high`` ((rows, cols) bool: the cells it cannot
    stand over): one entry per yaw with any."""
    out = []
    for _, _, _, kx, ky in footprints(good, margin_m, resolution_m, yaws):
        if ky > too_high.shape[0] or kx > too_high.shape[1]:
            continue
        fits = window_sum(too_high, kx, ky) == 0  # windows with no such cell
        total = float(np.count_nonzero(fits))
        if total > 0:
            out.append(_RoomFor(kx, ky, good.d_m, integral(fits), total))
    return out


def _room_taken(room: list[_RoomFor], ii, jj, kx: int, ky: int, top_m: np.ndarray, H_m: float) -> np.ndarray:
    """(n,) mean share of the demanding goods' fitting windows that an item in windows ``(ii, jj)``
    ((n,) int rows and columns; ``kx x ky`` cells) with tops ``top_m`` ((n,) metres) takes away:
    those it overlaps, where the good would no longer fit on top of it. The mean is over the
    entries of ``room``, one per good and yaw. The item's window includes its margin: the
    operator's placement error may put the item anywhere in it."""
    taken = np.zeros(len(ii))
    for g in room:
        rows, cols = g.fits_integral.shape[0] - 1, g.fits_integral.shape[1] - 1
        # Good windows overlapping the item's: they start up to the good's size before it, and before its end.
        i0, i1 = np.clip(ii - g.ky + 1, 0, rows), np.clip(ii + ky, 0, rows)
        j0, j1 = np.clip(jj - g.kx + 1, 0, cols), np.clip(jj + kx, 0, cols)
        overlapped = range_sum(g.fits_integral, i0, i1, j0, j1)
        taken += np.where(top_m + g.d_m > H_m + 1e-9, overlapped, 0.0) / g.total
    return taken / max(len(room), 1)


def plan_smart(
    hm: HeightMap, item: Item, config, rng=None, goods: Sequence[Item] = (), params: SmartParams | None = None
) -> Placement:
    """Plan one item (see the module docstring); ``goods``: the assortment that may arrive later."""
    t0 = time.perf_counter()
    P = params or SmartParams()
    r = hm.resolution_m
    L, W, H = hm.container_size_m
    heights = hm.heights_m
    padded = padded_heights(heights)
    S = integral(heights)  # of the unpadded heights: window (i, j) starts at cell (i, j)
    room = _room_for(hm, goods, config.margin_m, config.yaws, P.demanding) if P.w_room else []
    ranked: list[tuple] = []
    for o in orientations(hm, item, config.margin_m, config.yaws):
        M = o.M
        if M.size == 0:
            continue
        feasible = M + item.d_m <= H + 1e-9
        if not feasible.any():
            continue
        Mp = np.pad(M, 1, constant_values=WALL_M)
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
        mx, my = inner_offsets(o, config.margin_m, r)
        ax, ay = o.kx - 2 * mx, o.ky - 2 * my
        gap = ell - rect_sum(S, ii + my, jj + mx, ax, ay) / (ax * ay)
        corner = (x + y) / (L + W)
        cheap = P.w_top * (ell + item.d_m) / H + P.w_waste * gap / H + P.w_corner * corner
        if room:
            cheap = cheap + P.w_room * _room_taken(room, ii, jj, o.kx, o.ky, ell + item.d_m, H)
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
    # Stable positions, best score first, until enough are found; the exact hull test runs only
    # where the quadrant tests do not settle it, at most ``hull_tests`` times.
    accepted, tested = 0, 0
    order = np.argsort(score, kind="stable")
    for n, k in enumerate(order):
        if accepted >= P.top_k:
            score[order[n:]] = np.inf
            break
        stable, hull = rests_stably(
            padded, o, int(ii[k]), int(jj[k]), float(ell[k]), mx, my, P.support, res_m, tested < P.hull_tests
        )
        tested += hull
        accepted += stable
        if not stable:
            score[k] = np.inf
    return score
