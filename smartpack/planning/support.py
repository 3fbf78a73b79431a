"""Will the item rest stably? The support check shared by the planners that make one.

An item resting at height ``ell`` is supported by the cells under its footprint (without the
margin) that are within ``tol_m`` below ``ell``. It rests stably when its centre lies at least
``hull_margin_m`` inside the convex hull of those cells: a rigid box whose centre of mass is over
its support polygon does not tip. Support in all four quadrants of the footprint puts the centre
inside the hull, and no support on one side of a centre line keeps it out: only the positions
these fast tests do not settle get the exact hull test. Planners test positions one at a time,
best first, and stop at the first (or the first few) stable ones.

Positions are windows of an ``Orientation`` (``cost.py``); heights come padded by one wall cell
on every side (``padded_heights``), so window ``(i, j)`` starts at padded cell ``(i + 1, j + 1)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from smartpack.planning.cost import range_sum

WALL_M = 10.0  # height standing in for the walls around the grid
_LEVEL_M = 0.004  # maybe_supported: rest heights this close share one integral image


@dataclass(frozen=True)
class SupportRule:
    """Tolerances of the support check; defaults say where they come from."""

    tol_m: float = 0.005  # a cell supports the item when this close below its rest height (as World.is_stable)
    hull_margin_m: float = 0.005  # the centre must lie this far inside the support's hull (the 5 mm margin)
    quadrant_min: float = 0.05  # fast path: share of each footprint quadrant that must be supported


def padded_heights(heights_m: np.ndarray) -> np.ndarray:
    """(rows + 2, cols + 2) heights with a ring of walls around the grid, of ``heights_m``'s dtype."""
    rows, cols = heights_m.shape
    out = np.full((rows + 2, cols + 2), WALL_M, dtype=heights_m.dtype)  # np.pad does this 5x slower
    out[1:-1, 1:-1] = heights_m
    return out


def inner_offsets(o, margin_m: float, resolution_m: float) -> tuple[int, int]:
    """(mx, my): cells of margin between the window's edge and the item itself."""
    m = int(round(margin_m / resolution_m))
    return min(m, (o.kx - 1) // 2), min(m, (o.ky - 1) // 2)


def support_mask(padded: np.ndarray, o, i: int, j: int, ell: float, mx: int, my: int, rule: SupportRule) -> np.ndarray:
    """(ky - 2 my, kx - 2 mx) bool: the cells under window ``(i, j)``'s item (without its margin)
    that support it when it rests at ``ell`` (within ``rule.tol_m`` below)."""
    return padded[i + 1 + my : i + 1 + o.ky - my, j + 1 + mx : j + 1 + o.kx - mx] >= ell - rule.tol_m


def quadrant_tests(support: np.ndarray, rule: SupportRule) -> tuple[bool, bool]:
    """Fast tests on a support mask: (sufficient, necessary).

    sufficient: support in all four quadrants (the centre is then inside the support's hull, though
    not always by ``hull_margin_m``: a strip of support along a centre line passes it);
    necessary: support on both sides of both centre lines (else no hull holds the centre strictly inside).
    """
    rows, cols = support.shape
    i_lo, i_hi = (rows + 1) // 2, rows // 2  # the low half ends at i_lo, the high half starts at i_hi:
    j_lo, j_hi = (cols + 1) // 2, cols // 2  # odd sides share the centre line; all quadrants are i_lo x j_lo
    u = support.view(np.uint8)  # cv2.countNonZero: a third of numpy's time on these small views
    counts = [cv2.countNonZero(q) for q in (u[:i_lo, :j_lo], u[:i_lo, j_hi:], u[i_hi:, :j_lo], u[i_hi:, j_hi:])]
    sufficient = min(counts) >= max(rule.quadrant_min * i_lo * j_lo, 1)
    low_low, low_high, high_low, high_high = (c > 0 for c in counts)
    necessary = (low_low or low_high) and (high_low or high_high) and (low_low or high_low) and (low_high or high_high)
    return sufficient, necessary


def rests_stably(
    padded: np.ndarray, o, i: int, j: int, ell: float, mx: int, my: int, rule: SupportRule, resolution_m: float,
    exact: bool = True,
) -> tuple[bool, bool]:
    """Does window ``(i, j)`` of ``o`` rest stably at ``ell``? (stable, whether the hull test ran).

    The quadrant tests settle most windows; the others get the exact hull test, or with
    ``exact=False`` (a caller out of its budget of hull tests) count as not stable.
    """
    support = support_mask(padded, o, i, j, ell, mx, my, rule)
    sufficient, necessary = quadrant_tests(support, rule)
    if sufficient or not necessary or not exact:
        return sufficient, False
    return centre_inside_support(support, rule.hull_margin_m / resolution_m), True


def centre_inside_support(support: np.ndarray, margin_cells: float) -> bool:
    """True when the centre of the (rows, cols) bool mask lies ``margin_cells`` inside its hull.

    Cell (row a, col b) is the square [b, b + 1) x [a, a + 1); the hull of the supported squares
    is the hull of each row's outermost squares' corners.
    """
    rows, cols = support.shape
    any_row = support.any(axis=1)
    if not any_row.any():
        return False
    a = np.nonzero(any_row)[0]
    left = np.argmax(support[a], axis=1)
    right = cols - np.argmax(support[a, ::-1], axis=1)
    pts = np.concatenate([
        np.column_stack([left, a]), np.column_stack([left, a + 1]),
        np.column_stack([right, a]), np.column_stack([right, a + 1]),
    ]).astype(np.float32)
    hull = cv2.convexHull(pts)
    if len(hull) < 3:
        return False
    return cv2.pointPolygonTest(hull, (cols / 2.0, rows / 2.0), True) >= margin_cells


def maybe_supported(padded: np.ndarray, o, ii, jj, ell, mx: int, my: int, rule: SupportRule) -> np.ndarray:
    """(n,) bool: the necessary quadrant test for many windows ``(ii, jj)`` of ``o`` at once.

    False only where ``rests_stably`` would say no. Windows whose rest heights lie within 4 mm of
    each other share one integral image of the support, taken at the group's lowest rest height,
    which counts every cell the exact test would count (and a few more).
    """
    I0, J0 = ii + 1 + my, jj + 1 + mx
    I1, J1 = ii + 1 + o.ky - my, jj + 1 + o.kx - mx
    Ic, Jc = (I0 + I1) // 2, (J0 + J1) // 2  # the high halves start here
    Ic_lo, Jc_lo = (I0 + I1 + 1) // 2, (J0 + J1 + 1) // 2  # the low halves end here (odd sides share the centre line)
    out = np.zeros(len(ii), bool)
    levels = np.floor(ell / _LEVEL_M).astype(np.int64)
    for lv in np.unique(levels):
        g = np.nonzero(levels == lv)[0]
        S = cv2.integral((padded >= float(ell[g].min()) - rule.tol_m).astype(np.uint8))
        i0, i1, ic, ic_lo = I0[g], I1[g], Ic[g], Ic_lo[g]
        j0, j1, jc, jc_lo = J0[g], J1[g], Jc[g], Jc_lo[g]
        out[g] = (
            (range_sum(S, i0, ic_lo, j0, j1) > 0) & (range_sum(S, ic, i1, j0, j1) > 0)
            & (range_sum(S, i0, i1, j0, jc_lo) > 0) & (range_sum(S, i0, i1, jc, j1) > 0)
        )
    return out


def first_stable(
    padded: np.ndarray, o, ii, jj, ell, score, mx: int, my: int, rule: SupportRule, resolution_m: float,
    batch: int = 256, max_hull_tests: int = 256,
) -> int | None:
    """Index of the lowest-``score`` window that rests stably, or None.

    Windows are taken best score first, ``batch`` at a time; ``maybe_supported`` rules out most
    of a batch at once where few positions are stable. After ``max_hull_tests`` exact tests (a
    bound on the decision time) only windows with support in all four quadrants are accepted.
    """
    order = np.argsort(score, kind="stable")
    tested = 0
    for start in range(0, len(order), batch):
        sel = order[start : start + batch]
        for k in sel[maybe_supported(padded, o, ii[sel], jj[sel], ell[sel], mx, my, rule)]:
            stable, hull = rests_stably(
                padded, o, int(ii[k]), int(jj[k]), float(ell[k]), mx, my, rule, resolution_m, tested < max_hull_tests
            )
            tested += hull
            if stable:
                return int(k)
    return None
