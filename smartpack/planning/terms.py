"""The packing-quality terms ``smart`` scores positions by, shared with its rollouts' base planner.

Both planners score a window of an ``Orientation`` (``cost.py``) the same way, on their own grid
(``smart`` on the height map's cells, the rollouts on a coarse copy): the cheap terms over every
candidate window at once (``cheap_score``), then the side terms (``side_terms``) on the best few.
Heights come padded by one wall cell on every side (``support.padded_heights``), so window
``(i, j)`` starts at padded cell ``(i + 1, j + 1)``.
"""

from __future__ import annotations

import functools

import numpy as np

from smartpack.planning.support import padded_heights


def justified(M: np.ndarray, feasible: np.ndarray, tol_m: float) -> np.ndarray:
    """(rows, cols) bool: the feasible windows blocked on an x side and on a y side (a wall, or a window
    ``tol_m`` higher next to it); all feasible ones when none is. A window that could slide toward a
    side without dropping is dominated by the one it slides to."""
    Mp = padded_heights(M)
    top = M + tol_m
    jx = (Mp[1:-1, :-2] > top) | (Mp[1:-1, 2:] > top)
    jy = (Mp[:-2, 1:-1] > top) | (Mp[2:, 1:-1] > top)
    cand = feasible & jx & jy
    return cand if cand.any() else feasible


def cheap_score(P, rest_m, gap_m, x_m, y_m, d_m: float, size_m) -> np.ndarray:
    """``w_top * top / H + w_waste * gap / H + w_corner * (x + y) / (L + W)`` (lower is better), broadcast.

    ``P``: the weights (``smart.SmartParams``); ``gap_m``: the mean empty height trapped under the item.
    """
    L, W, H = size_m
    return P.w_top * (rest_m + d_m) / H + P.w_waste * gap_m / H + P.w_corner * ((x_m + y_m) / (L + W))


def side_terms(padded: np.ndarray, I0, J0, kx: int, ky: int, rest_m, d_m: float,
               level_tol_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(contact, level), each (n,) in [0, 1], of the windows starting at padded cells ``(I0, J0)``.

    The border is the ring of cells one cell outside the window; every window lies inside ``padded``'s
    wall ring, as the planners' windows do. contact: the mean share of the item's
    side height that the border covers (walls and neighbours up to the item's top); level: the share of
    the border within ``level_tol_m`` of the item's top.
    """
    e = np.asarray(rest_m, dtype=np.float64)[:, None]
    base = np.asarray(I0) * padded.shape[1] + np.asarray(J0)
    border = padded.ravel()[base[:, None] + _ring(kx, ky, padded.shape[1])]
    n = border.shape[1]
    contact = np.clip((border - e) / d_m, 0.0, 1.0).sum(axis=1) / n  # .mean, without its per-call overhead
    level = np.count_nonzero(np.abs(border - (e + d_m)) <= level_tol_m, axis=1) / n
    return contact, level


@functools.lru_cache(maxsize=1024)
def _ring(kx: int, ky: int, cols: int) -> np.ndarray:
    """(2 ky + 2 kx,) flat offsets, in a C-ordered grid of ``cols`` columns, of the ring of cells around a
    ``kx x ky`` window from its first cell: the column left of it, the one right, the row before, the row
    after."""
    ar_y, ar_x = np.arange(ky) * cols, np.arange(kx)
    ring = np.concatenate([ar_y - 1, ar_y + kx, ar_x - cols, ar_x + ky * cols])
    ring.flags.writeable = False
    return ring
