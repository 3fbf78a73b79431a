"""The project's planner: exhaustive search with a support check and packing-quality terms.

Every window of both yaws (0 and 90 deg in the container) is a position; the item rests at the
window maximum ``M`` (the lowest height its footprint, grown by the margin, clears). Positions
that could slide toward -x/+x and -y/+y without dropping are dominated by the position they
slide to, so only positions blocked on an x side and on a y side (by a wall or something higher)
are scored. The score (lower is better) prefers, in order of weight: a low top, little empty
volume trapped under the item, a large share of the item's side area against walls or
neighbours, tops level with the neighbours, and one corner of the container. A position is kept
only when the item rests stably (``support.py``, the check ``dbl`` and ``hm`` share): its centre
lies inside the convex hull of the cells that support it, tested best score first (with
``w_space`` not 0, an analysis option, the kept positions are also weighed by the largest empty box
they leave: ``space.py``). This greedy decision takes a few milliseconds at 2 mm cells on a 600 x 400
crate.

Told what may come (``goods``: the assortment or the rest of the order, ``knowledge.py``), the
planner looks ahead: the best few stable positions are compared by rollouts that pack sampled
futures on a coarse grid (``lookahead.py``), and the one with the most expected volume packed
wins. Told nothing, it is the greedy planner.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import NamedTuple

import numpy as np

from smartpack.domain import Item, Placement
from smartpack.heightmap import HeightMap
from smartpack.planning.cost import integral, orientations, rect_sum
from smartpack.planning.knowledge import Knowledge
from smartpack.planning.lookahead import CoarseMap, LookaheadParams, choose_by_rollouts
from smartpack.planning.space import covered, largest_free_m3
from smartpack.planning.support import (
    SupportRule,
    inner_offsets,
    padded_heights,
    rests_stably,
)
from smartpack.planning.terms import cheap_score, justified, side_terms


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
    # The largest empty box a position leaves / the container's volume (space.py), among the kept
    # positions. Off by default: at 2.0 it gains on the tuning set and loses on large parcels of the
    # held-out sets (docs/benchmarks.md, "The free space a placement leaves, tried").
    w_space: float = 0.0
    space_cell_m: float = 0.02  # the coarse grid that box is measured on (above 0)
    justify_tol_m: float = 0.003  # a side is blocked when the neighbour window is this much higher
    level_tol_m: float = 0.005  # a neighbour cell is level with the item's top within this
    batch: int = 128  # candidates scored in full at a time, best cheap score first
    hull_tests: int = 64  # exact hull tests per batch at most (quadrant support needs none)
    top_k: int = 8  # stable positions kept per orientation
    support: SupportRule = SupportRule()  # when the item rests stably (support.py)
    lookahead: LookaheadParams = field(default_factory=LookaheadParams)  # told what may come (lookahead.py)

    @classmethod
    def changed(cls, changes: Sequence[str]) -> SmartParams:
        """The defaults with ``changes`` applied, each ``"k=v"``: a number for one of the fields above that
        hold one (a benchmark's variant of the planner); raises ValueError naming a bad one."""
        numeric = {f.name: type(f.default) for f in fields(cls) if type(f.default) in (int, float)}
        out: dict[str, float | int] = {}
        for change in changes:
            key, sep, value = change.strip().partition("=")
            if not sep or key not in numeric:
                raise ValueError(f"expected k=v with k a SmartParams field ({', '.join(numeric)}), got {change!r}")
            if key in out:
                raise ValueError(f"{key} is given twice")
            try:
                number = float(value)
            except ValueError:
                raise ValueError(f"{key}: expected a number, got {value!r}") from None
            least = 0 if key == "hull_tests" else 1  # no hull test: the quadrant tests alone; no batch: nothing
            if numeric[key] is int and not (math.isfinite(number) and number == int(number) and number >= least):
                raise ValueError(f"{key}: expected a whole number of at least {least}, got {value!r}")
            if not math.isfinite(number):
                raise ValueError(f"{key}: expected a finite number, got {value!r}")
            if key == "space_cell_m" and number <= 0:
                raise ValueError(f"{key}: expected a cell size above 0 m, got {value!r}")
            out[key] = numeric[key](number)
        return replace(cls(), **out)


class Position(NamedTuple):
    """A stable position of the item, as ``ranked_positions`` scores it (lower score is better)."""

    score: float
    yaw_rad: float
    x_m: float
    """Footprint centre, container frame, metres."""
    y_m: float
    rest_m: float
    """Height the item rests at (its bottom), metres."""
    sx_m: float
    """Item side along container x, metres."""
    sy_m: float


def ranked_positions(hm: HeightMap, item: Item, config, P: SmartParams) -> list[Position]:
    """Up to ``P.top_k`` stable positions per yaw, best score first (the first is the greedy choice)."""
    r = hm.resolution_m
    L, W, H = hm.container_size_m
    heights = hm.heights_m
    padded = padded_heights(heights)
    S = integral(heights)  # of the unpadded heights: window (i, j) starts at cell (i, j)
    ranked: list[Position] = []
    for o in orientations(hm, item, config.margin_m, config.yaws):
        M = o.M
        if M.size == 0:
            continue
        feasible = M + item.d_m <= H + 1e-9
        if not feasible.any():
            continue
        cand = justified(M, feasible, P.justify_tol_m)
        ii, jj = np.nonzero(cand)
        xs, ys = o.centres(hm, config.margin_m)
        x, y, ell = xs[jj], ys[ii], M[ii, jj].astype(np.float64)
        # Inner footprint (the item without its margin) in cells, relative to the window.
        mx, my = inner_offsets(o, config.margin_m, r)
        ax, ay = o.kx - 2 * mx, o.ky - 2 * my
        gap = ell - rect_sum(S, ii + my, jj + mx, ax, ay) / (ax * ay)
        cheap = cheap_score(P, ell, gap, x, y, item.d_m, (L, W, H))
        order = np.argsort(cheap, kind="stable")
        for start in range(0, len(order), P.batch):
            sel = order[start : start + P.batch]
            score = _score_batch(padded, o, item, P, ii[sel], jj[sel], ell[sel], cheap[sel], mx, my, r)
            if np.isfinite(score).any():
                for k in np.argsort(score)[: P.top_k]:
                    if np.isfinite(score[k]):
                        ranked.append(Position(float(score[k]), o.yaw_rad, float(x[sel][k]), float(y[sel][k]),
                                               float(ell[sel][k]), o.sx_m, o.sy_m))
                break
    if P.w_space and ranked:
        ranked = _with_space(hm, ranked, item, P)
    ranked.sort(key=lambda c: c.score)  # stable: on a tie the first yaw's position first
    return ranked


def _with_space(hm: HeightMap, ranked: list[Position], item: Item, P: SmartParams) -> list[Position]:
    """``ranked`` with ``w_space`` times the share of the container's volume its largest empty box would
    keep after each position taken off its score (``space.py``)."""
    cm = CoarseMap(hm, P.space_cell_m)
    maps = np.stack([covered(cm.heights, cm.cell_m, p.x_m, p.y_m, p.sx_m, p.sy_m, p.rest_m + item.d_m) for p in ranked])
    share = largest_free_m3(maps, cm.cell_m, cm.H) / (cm.L * cm.W * cm.H)
    return [p._replace(score=p.score - P.w_space * float(s)) for p, s in zip(ranked, share)]


def plan_smart(
    hm: HeightMap, item: Item, config, rng=None, goods: Knowledge | Sequence[Item] = (),
    params: SmartParams | None = None,
) -> Placement:
    """Plan one item (see the module docstring).

    ``goods``: what may come (a ``Knowledge``, or a sequence of items: an assortment, each entry one
    arrival); told something and with ``config.rollouts`` > 0 the planner looks ahead, else it is
    greedy. ``rng`` seeds the rollouts' sampled futures (None: seed 0, so a decision is repeatable).
    """
    t0 = time.perf_counter()
    P = params or SmartParams()
    ranked = ranked_positions(hm, item, config, P)
    if not ranked:
        return Placement(
            reason="no feasible placement: no stable position under H_max",
            w_m=item.w_m, h_m=item.h_m, d_m=item.d_m, decision_s=time.perf_counter() - t0, planner="smart",
        )
    knowledge = Knowledge.of(goods)
    rollouts = config.rollouts
    best, used = ranked[0], 0
    if knowledge and rollouts > 0:
        best, used = choose_by_rollouts(hm, item, ranked, knowledge, config, P, rollouts,
                                        np.random.default_rng(0 if rng is None else rng))
    return Placement(best.x_m, best.y_m, best.yaw_rad, best.rest_m, best.score, item.w_m, item.h_m, item.d_m, "",
                     time.perf_counter() - t0, "smart", knowledge.kind, used)


def _score_batch(padded, o, item, P: SmartParams, ii, jj, ell, cheap, mx, my, res_m: float) -> np.ndarray:
    """Full scores of a batch of positions; inf where the item would not rest stably."""
    kx, ky = o.kx, o.ky
    d = item.d_m
    contact, level = side_terms(padded, ii + 1, jj + 1, kx, ky, ell, d, P.level_tol_m)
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
