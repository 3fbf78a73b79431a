"""The paper's planner: differential evolution over (h_thres, p), three runs, best kept."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
from scipy.optimize import NonlinearConstraint, differential_evolution

from smartpack.domain import INFEASIBLE_COST, Item, Placement
from smartpack.heightmap import HeightMap
from smartpack.planning.cost import (
    eq1_cost,
    footprint_cells,
    segments,
    window_max,
)
from smartpack.planning.exact import eq1_from_config

# With constraint handling, a run whose population holds no feasible candidate never passes SciPy's
# convergence test and would go on for maxiter (1000) generations, about 2 s: an item that fits
# nowhere would wait about 6 s for its "no placement". On catalog containers 99% of the runs that
# found a feasible candidate found it by the eighth generation (benchmarks/de_first_feasible.py,
# docs/planning.md), so a run gives up after 50 without one; that closes about one container in
# 40 early.
GIVE_UP_GENERATIONS = 50


class _Yaw:
    """One yaw for DE: continuous centres map to the cells the grown footprint covers."""

    def __init__(self, hm: HeightMap, yaw: float, sx: float, sy: float, margin_m: float):
        r = hm.resolution_m
        rows, cols = hm.shape
        self.yaw, self.sx, self.sy = yaw, sx, sy
        self.gx, self.gy = sx + 2 * margin_m, sy + 2 * margin_m
        self.x_lo, self.x_hi = self.gx / 2, cols * r - self.gx / 2
        self.y_lo, self.y_hi = self.gy / 2, rows * r - self.gy / 2
        self.ok = self.x_hi >= self.x_lo - 1e-12 and self.y_hi >= self.y_lo - 1e-12
        kx, ky = footprint_cells(sx, margin_m, r), footprint_cells(sy, margin_m, r)
        # A footprint off the cell lattice covers kx or kx + 1 columns (ky or ky + 1 rows).
        self.tables = {
            (a, b): window_max(hm.heights_m, kx + a, ky + b) for a in (0, 1) for b in (0, 1)
        } if self.ok else {}
        self.r, self.rows, self.cols = r, rows, cols

    def max_under(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        r = self.r
        j0 = np.floor((x - self.gx / 2) / r + 1e-9).astype(int)
        j1 = np.ceil((x + self.gx / 2) / r - 1e-9).astype(int)
        i0 = np.floor((y - self.gy / 2) / r + 1e-9).astype(int)
        i1 = np.ceil((y + self.gy / 2) / r - 1e-9).astype(int)
        out = np.empty(x.shape, np.float64)
        k0x = self.tables[(0, 0)].shape[1]
        k0y = self.tables[(0, 0)].shape[0]
        kx = self.cols - k0x + 1
        ky = self.rows - k0y + 1
        a = np.clip(j1 - j0 - kx, 0, 1)
        b = np.clip(i1 - i0 - ky, 0, 1)
        for (aa, bb), M in self.tables.items():
            sel = (a == aa) & (b == bb)
            if not sel.any():
                continue
            if M.size == 0:  # the wider window does not fit: fall back to the lattice one
                M = self.tables[(0, 0)]
            jj = np.clip(j0[sel], 0, M.shape[1] - 1)
            ii = np.clip(i0[sel], 0, M.shape[0] - 1)
            out[sel] = M[ii, jj]
        return out


def plan_de(
    hm: HeightMap, item: Item, config, rng: np.random.Generator | int | None = None, goods=()
) -> Placement:
    """Minimise eq. (1) over (h_thres, p[, yaw]) with SciPy's differential evolution.

    DE settings are SciPy's defaults, except that the population is evaluated at once
    (``vectorized``, which implies ``updating="deferred"``) and the final L-BFGS-B polish is off
    (the cost is piecewise constant in h_thres and feasibility). ``config.de_runs`` runs (3 in the
    paper), the lowest cost kept. h_thres is rounded to the quantum; p is continuous, feasibility
    uses every cell the grown footprint touches.

    ``config.de_constraint``: ``"lampinen"`` makes ``A_f`` non-empty a constraint, handled as in the
    paper's DE reference [27] (Lampinen 2002, which SciPy's ``constraints`` implement): of two
    infeasible candidates the one whose footprint's highest cell rises less above h_thres (or whose
    top rises less over H_max) wins, so an infeasible population still moves toward the feasible
    ones. ``"penalty"``: every infeasible
    candidate costs 1,000,000 and nothing else; a wholly infeasible population then passes SciPy's
    convergence test at once and DE gives up although a placement exists (docs/planning.md).
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(rng)
    eq = eq1_from_config(config)
    segs = segments(hm, eq.segment_min_m)
    H = hm.H_max_m
    options = [(0.0, item.w_m, item.h_m)]
    if config.yaws == "axis" and abs(item.w_m - item.h_m) > 1e-9:
        options.append((math.pi / 2, item.h_m, item.w_m))
    yaws = [y for y in (_Yaw(hm, *o, config.margin_m) for o in options) if y.ok]
    if not yaws or item.d_m > H + 1e-9:
        p = Placement.none("no feasible placement: the item does not fit in the container", item, "de")
        return replace(p, decision_s=time.perf_counter() - t0)
    q = eq.h_quantum_m

    def decode(v: np.ndarray):
        h = np.round(v[0] / q) * q
        k = np.clip(np.round(v[3]).astype(int), 0, len(yaws) - 1) if len(v) > 3 else np.zeros(v.shape[1], int)
        x = np.empty(v.shape[1])
        y = np.empty(v.shape[1])
        for n, yw in enumerate(yaws):
            sel = k == n
            x[sel] = yw.x_lo + v[1, sel] * (yw.x_hi - yw.x_lo)
            y[sel] = yw.y_lo + v[2, sel] * (yw.y_hi - yw.y_lo)
        return h, x, y, k

    def rise_m(h, x, y, k) -> np.ndarray:
        """How far the grown footprint's highest cell rises above h_thres (feasible: <= 0), metres."""
        m = np.empty_like(h)
        for n, yw in enumerate(yaws):
            sel = k == n
            if sel.any():
                m[sel] = yw.max_under(x[sel], y[sel])
        return m - h

    def cost(v: np.ndarray) -> np.ndarray:
        h, x, y, k = decode(v)
        feasible = (rise_m(h, x, y, k) <= 1e-6) & (h + item.d_m <= H + 1e-9) & (h >= 0)
        return np.where(feasible, eq1_cost(h, x, y, segs, eq), INFEASIBLE_COST)

    def feasible_cost(v: np.ndarray) -> np.ndarray:  # SciPy calls it only for candidates that meet the constraint
        return eq1_cost(*decode(v)[:3], segs, eq)

    def violation_m(v: np.ndarray) -> np.ndarray:  # SciPy passes one candidate (N,) or a population (N, S)
        h, x, y, k = decode(v.reshape(v.shape[0], -1))
        # Rounding h_thres to the quantum can lift the item's top over H_max: that violates too.
        r = np.maximum(rise_m(h, x, y, k), h + item.d_m - H)
        return r[None, :] if v.ndim > 1 else r

    def give_up(intermediate_result) -> None:  # infeasible members have an infinite energy
        if intermediate_result.nit >= GIVE_UP_GENERATIONS and np.isinf(intermediate_result.population_energies).all():
            raise StopIteration

    if config.de_constraint == "lampinen":
        objective, constraints, callback = feasible_cost, NonlinearConstraint(violation_m, -np.inf, 1e-6), give_up
    elif config.de_constraint == "penalty":
        objective, constraints, callback = cost, (), None
    else:
        raise ValueError(f"planning.de_constraint must be lampinen or penalty, got {config.de_constraint!r}")

    bounds = [(0.0, max(H - item.d_m, 0.0)), (0.0, 1.0), (0.0, 1.0)]
    integrality = None
    if len(yaws) > 1:
        bounds.append((0.0, len(yaws) - 1.0))
        integrality = [False, False, False, True]
    best = None
    for _ in range(config.de_runs):
        res = differential_evolution(
            objective, bounds, rng=rng, polish=False, vectorized=True, updating="deferred",
            integrality=integrality, constraints=constraints, callback=callback,
        )
        if best is None or res.fun < best.fun:
            best = res
    dt = time.perf_counter() - t0
    h, x, y, k = decode(best.x.reshape(-1, 1))
    if best.fun >= INFEASIBLE_COST:  # with constraints an infeasible result's cost is inf
        p = Placement.none("no feasible placement found by DE", item, "de")
        return replace(p, decision_s=dt)
    return Placement(
        float(x[0]), float(y[0]), yaws[int(k[0])].yaw, float(h[0]), float(best.fun),
        item.w_m, item.h_m, item.d_m, "", dt, "de",
    )
