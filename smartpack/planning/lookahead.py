"""Looking ahead: compare a planner's best few positions by rollouts of sampled futures.

A container closes at the first item that fits nowhere, so a position is worth its item's volume
plus what can still be packed after it. Told what may come (``knowledge.py``), the planner samples
``rollouts`` futures (the rest of the order shuffled, or goods drawn by their frequencies) and
packs each of them, after each candidate position, with a fast base planner on a coarse copy of
the height map (``LookaheadParams.cell_m``, cells the maximum of the fine cells they cover), until
a good of the future fits nowhere. Every candidate sees the same futures (paired comparison); the
one with the most volume packed on average wins, if its paired gain over the greedy's own choice
(the first candidate) is more than ``min_gain`` of the container's volume and ``confidence``
standard errors (``order_confidence`` told the order, whose futures hold exactly the goods to come);
else the greedy's choice is kept. The candidates are the greedy
planner's stable positions, so the lookahead never proposes a position the greedy would reject.

The base planner scores as ``smart`` does, with its weights and terms (``terms.py``), so a rollout
packs the future as the planner itself would: among the windows where the good fits under H_max and
every quadrant of its footprint has support within ``support_tol_m`` of its rest height, those
blocked on an x side and a y side, the ``scored`` best by the cheap terms (top, trapped gap,
corner) get the side terms (contact with walls and neighbours, level tops), and the best is taken.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from smartpack.domain import Item
from smartpack.heightmap import HeightMap
from smartpack.planning.cost import footprints, integral, rect_sum, window_max
from smartpack.planning.knowledge import Knowledge
from smartpack.planning.support import padded_heights
from smartpack.planning.terms import cheap_score, justified, side_terms


@dataclass(frozen=True)
class LookaheadParams:
    """How the lookahead compares positions; defaults say where they come from."""

    candidates: int = 3  # positions compared, the greedy's choice first (docs/planning.md, "Lookahead")
    distinct_m: float = 0.02  # a position this close to a kept one at the same yaw is not another candidate
    cell_m: float = 0.010  # coarse grid of the rollouts (the 8-10 mm)
    horizon: int = 40  # goods packed per rollout at most
    min_gain: float = 0.0  # share of the container's volume a candidate must gain over the greedy's choice
    # ... and by this many standard errors of its paired mean gain: futures drawn from an assortment's
    # frequencies that miss a rare good must not move the item off the greedy's choice by chance
    # (docs/planning.md, "Lookahead").
    confidence: float = 2.0
    # Told the order, every future holds exactly the goods to come, only shuffled: a looser guard and
    # candidates further apart (chosen on the tuning set: docs/benchmarks.md, "The lookahead's guard").
    order_confidence: float = 1.0
    order_distinct_m: float = 0.05
    scored: int = 16  # windows per footprint the base planner scores in full, best cheap terms first
    support_tol_m: float = 0.005  # a quadrant supports when its highest cell is this close below the rest height


class CoarseMap:
    """A coarse height map for rollouts: (rows, cols) float32 heights of ``cell_m`` cells, and the crate."""

    def __init__(self, hm: HeightMap, cell_m: float):
        f = max(int(round(cell_m / hm.resolution_m)), 1)
        rows, cols = hm.shape[0] // f, hm.shape[1] // f  # whole coarse cells only: never past a wall
        h = hm.heights_m[: rows * f, : cols * f].reshape(rows, f, cols, f).max(axis=(1, 3))
        self.heights = np.ascontiguousarray(h, dtype=np.float32)
        self.cell_m = f * hm.resolution_m
        self.L, self.W, self.H = hm.container_size_m

    def cover(self, heights: np.ndarray, x_m: float, y_m: float, sx_m: float, sy_m: float, top_m: float) -> None:
        """Raise the cells whose centres lie under the ``sx x sy`` footprint centred at (x, y) to ``top_m``."""
        c = self.cell_m
        j0 = max(math.ceil((x_m - sx_m / 2) / c - 0.5 - 1e-9), 0)
        j1 = min(math.floor((x_m + sx_m / 2) / c - 0.5 + 1e-9), heights.shape[1] - 1)
        i0 = max(math.ceil((y_m - sy_m / 2) / c - 0.5 - 1e-9), 0)
        i1 = min(math.floor((y_m + sy_m / 2) / c - 0.5 + 1e-9), heights.shape[0] - 1)
        j1, i1 = max(j1, j0), max(i1, i0)  # at least one cell
        block = heights[i0 : i1 + 1, j0 : j1 + 1]
        np.maximum(block, np.float32(top_m), out=block)


class _BasePlanner:
    """The rollouts' fast planner on a ``CoarseMap`` (module docstring); ``W``: ``smart``'s weights."""

    def __init__(self, cm: CoarseMap, margin_m: float, yaws: str, P: LookaheadParams, W):
        self.cm, self.margin_m, self.yaws, self.P, self.W = cm, margin_m, yaws, P, W
        self._fp: dict[tuple[float, float, float], list] = {}
        self._centres: dict[tuple[int, int], tuple] = {}

    def footprints(self, good: Item) -> list:
        key = (good.w_m, good.h_m, good.d_m)
        if key not in self._fp:
            self._fp[key] = footprints(good, self.margin_m, self.cm.cell_m, self.yaws)
        return self._fp[key]

    def _xy(self, kx: int, ky: int) -> tuple[np.ndarray, np.ndarray]:
        """Window centres (x per column, y per row), metres, of a ``kx x ky`` footprint."""
        key = (kx, ky)
        if key not in self._centres:
            c = self.cm.cell_m
            rows, cols = self.cm.heights.shape
            self._centres[key] = (np.arange(cols - kx + 1) * c + kx * c / 2, np.arange(rows - ky + 1) * c + ky * c / 2)
        return self._centres[key]

    def positions(self, heights: np.ndarray, good: Item, n: int = 1) -> list[tuple[float, ...]]:
        """Up to ``n`` positions of ``good`` on ``heights``, best first: (score, x_m, y_m, sx_m, sy_m, top_m).

        ``n`` = 1 is the base planner's choice; more give each footprint's ``n`` best, merged by score
        (a search over the base planner's own positions, ``benchmarks/cut_bound.py``)."""
        cm, P, W = self.cm, self.P, self.W
        d = good.d_m
        rows, cols = heights.shape
        S = padded = None
        found: list[tuple[float, float, float, float, float, float]] = []
        for _, sx, sy, kx, ky in self.footprints(good):
            if kx > cols or ky > rows:
                continue
            M = window_max(heights, kx, ky)
            ok = M <= np.float32(cm.H - d + 1e-6)  # 1 um: float32 tops drift by an ulp per good stacked
            if not ok.any():
                continue
            qx, qy = (kx + 1) // 2, (ky + 1) // 2  # quadrants (overlapping on odd sides)
            Q = window_max(heights, qx, qy)
            nr, nc = M.shape
            ox, oy = kx - qx, ky - qy
            q = np.minimum(np.minimum(Q[:nr, :nc], Q[:nr, ox : ox + nc]),
                           np.minimum(Q[oy : oy + nr, :nc], Q[oy : oy + nr, ox : ox + nc]))
            ok &= q >= M - np.float32(P.support_tol_m)
            if not ok.any():
                continue
            if S is None:
                S, padded = integral(heights), padded_heights(heights)
            cand = justified(M, ok, W.justify_tol_m)
            ii, jj = np.nonzero(cand)
            x, y = self._xy(kx, ky)
            rest = M[ii, jj].astype(np.float64)
            gap = rest - rect_sum(S, ii, jj, kx, ky) / (kx * ky)
            cheap = cheap_score(W, rest, gap, x[jj], y[ii], d, (cm.L, cm.W, cm.H))
            top = np.argsort(cheap, kind="stable")[: P.scored]
            contact, level = side_terms(padded, ii[top] + 1, jj[top] + 1, kx, ky, rest[top], d, W.level_tol_m)
            score = cheap[top] - W.w_contact * contact - W.w_level * level
            for k in [int(np.argmin(score))] if n == 1 else np.argsort(score, kind="stable")[:n]:
                t = top[k]
                found.append((float(score[k]), float(x[jj[t]]), float(y[ii[t]]), sx, sy, float(rest[t]) + d))
        found.sort(key=lambda f: f[0])  # stable: on a tie the earlier footprint, as the single best
        return found[:n]

    def place(self, heights: np.ndarray, good: Item) -> bool:
        """Put ``good`` at its best position on ``heights`` (changed in place); False when it fits nowhere."""
        best = self.positions(heights, good, 1)
        if not best:
            return False
        _, x, y, sx, sy, top_m = best[0]
        self.cm.cover(heights, x, y, sx, sy, top_m)
        return True

    def rollout(self, heights: np.ndarray, future: list[Item]) -> float:
        """m^3 packed from ``future`` in order on a copy of ``heights``, until a good fits nowhere."""
        h = heights.copy()
        packed = 0.0
        for good in future:
            if not self.place(h, good):
                break
            packed += good.w_m * good.h_m * good.d_m
        return packed


def distinct_candidates(ranked: list, n: int, distinct_m: float) -> list:
    """Up to ``n`` of ``ranked`` (best first), skipping any within ``distinct_m`` of a kept one at the same yaw."""
    kept: list = []
    for p in ranked:
        if len(kept) >= n:
            break
        if all(p.yaw_rad != q.yaw_rad or math.hypot(p.x_m - q.x_m, p.y_m - q.y_m) >= distinct_m for q in kept):
            kept.append(p)
    return kept


def rollout_values(
    hm: HeightMap, item: Item, candidates: list, knowledge: Knowledge, config, W, rollouts: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """(candidates, rollouts) m^3 packed after each candidate in each sampled future (the same futures for all).

    ``W``: ``smart.SmartParams`` (its weights, and the lookahead's ``W.lookahead``)."""
    P = W.lookahead
    cm = CoarseMap(hm, P.cell_m)
    base = _BasePlanner(cm, config.margin_m, config.yaws, P, W)
    futures = [knowledge.sample(rng, P.horizon) for _ in range(rollouts)]
    values = np.zeros((len(candidates), rollouts))
    for a, p in enumerate(candidates):
        h = cm.heights.copy()
        cm.cover(h, p.x_m, p.y_m, p.sx_m, p.sy_m, p.rest_m + item.d_m)
        for b, future in enumerate(futures):
            values[a, b] = base.rollout(h, future)
    return values


def choose_by_rollouts(
    hm: HeightMap, item: Item, ranked: list, knowledge: Knowledge, config, W, rollouts: int,
    rng: np.random.Generator,
):
    """(position, rollouts run): the candidate of ``ranked`` with the most expected volume packed after it.

    ``ranked``: the greedy planner's positions, best first (each with ``x_m, y_m, yaw_rad, rest_m,
    sx_m, sy_m``); ``W``: ``smart.SmartParams``. With a single distinct candidate no rollout runs and the
    greedy's choice is kept.
    """
    P = W.lookahead
    order = knowledge.kind == "order"
    candidates = distinct_candidates(ranked, P.candidates, P.order_distinct_m if order else P.distinct_m)
    if len(candidates) < 2:
        return ranked[0], 0
    values = rollout_values(hm, item, candidates, knowledge, config, W, rollouts, rng)
    k = better_than_greedy(values, P.min_gain * container_volume_m3(hm), P.order_confidence if order else P.confidence)
    return candidates[k], len(candidates) * rollouts


def better_than_greedy(values: np.ndarray, min_gain_m3: float, confidence: float) -> int:
    """Index of the candidate to take from (candidates, rollouts) ``values``: the one with the largest
    mean gain over candidate 0 (the greedy's choice) among those whose paired gain exceeds both
    ``min_gain_m3`` and ``confidence`` standard errors of its mean; 0 when none does."""
    if values.shape[1] == 0:
        return 0
    gain = values[1:] - values[:1]  # paired: the same futures
    mean = gain.mean(axis=1)
    se = gain.std(axis=1, ddof=1) / np.sqrt(gain.shape[1]) if gain.shape[1] > 1 else np.zeros(len(mean))
    ok = (mean > min_gain_m3) & (mean > confidence * se)
    if not ok.any():
        return 0
    return 1 + int(np.argmax(np.where(ok, mean, -np.inf)))


def container_volume_m3(hm: HeightMap) -> float:
    """The container's volume, m^3."""
    L, W, H = hm.container_size_m
    return L * W * H
