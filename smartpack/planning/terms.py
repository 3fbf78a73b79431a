"""The packing-quality terms ``smart`` scores positions by, shared with its rollouts' base planner.

Both planners score a window of an ``Orientation`` (``cost.py``) the same way, on their own grid
(``smart`` on the height map's cells, the rollouts on a coarse copy): the cheap terms over every
candidate window at once (``cheap_score``), then the side terms (``side_terms``) on the best few.
Heights come padded by one wall cell on every side (``support.padded_heights``), so window
``(i, j)`` starts at padded cell ``(i + 1, j + 1)``.
"""

from __future__ import annotations

import math

import numpy as np

from smartpack.planning.support import WALL_M


def justified(M: np.ndarray, feasible: np.ndarray, tol_m: float) -> np.ndarray:
    """(rows, cols) bool: the feasible windows blocked on an x side and on a y side (a wall, or a window
    ``tol_m`` higher next to it); all feasible ones when none is. A window that could slide toward a
    side without dropping is dominated by the one it slides to."""
    Mp = np.pad(M, 1, constant_values=WALL_M)
    top = M + tol_m
    jx = (Mp[1:-1, :-2] > top) | (Mp[1:-1, 2:] > top)
    jy = (Mp[:-2, 1:-1] > top) | (Mp[2:, 1:-1] > top)
    cand = feasible & jx & jy
    return cand if cand.any() else feasible


def height_scale_m(size_m, floor_ratio: float = math.inf) -> float:
    """The length (metres) the height terms of ``cheap_score`` divide by: ``min(H, floor_ratio * (L + W))``.

    ``size_m``: the container's inner (L, W, H), metres; ``floor_ratio``: dimensionless
    (``SmartParams.height_scale_floor_ratio``). With ``inf`` the scale is the container's height H.
    With 0.5 it is H for a crate whose height is at most the mean of its floor's sides (the
    600 x 400 x 300 mm crate: 0.3 m; the 400 mm RS-like cube: 0.4 m), and that mean for a taller
    target (the 800 x 700 x 2000 mm roll container: 0.75 m, not 2 m), so a millimetre of height
    weighs against the corner term's millimetre of floor, ``(x + y) / (L + W)``, as in a crate
    whose height is the floor's scale, however tall the target.
    """
    L, W, H = size_m
    return float(min(H, floor_ratio * (L + W)))


def cheap_score(P, rest_m, gap_m, x_m, y_m, d_m: float, size_m, surface_mean_m: float = 0.0) -> np.ndarray:
    """``w_top * top / S + w_waste * gap / S + w_corner * (x + y) / (L + W)`` (lower is better), broadcast.

    ``P``: the weights (``smart.SmartParams``); ``gap_m``: the mean empty height trapped under the item;
    ``S``: ``height_scale_m(size_m, P.height_scale_floor_ratio)``, metres. With
    ``P.top_band_floor_ratio`` > 0, ``top`` counts only above ``surface_mean_m`` (the height map's
    mean, metres) plus that ratio times ``L + W``.
    """
    L, W, _ = size_m
    S = height_scale_m(size_m, P.height_scale_floor_ratio)
    top = rest_m + d_m
    if P.top_band_floor_ratio > 0:
        top = np.maximum(top - (surface_mean_m + P.top_band_floor_ratio * (L + W)), 0.0)
    return P.w_top * top / S + P.w_waste * gap_m / S + P.w_corner * ((x_m + y_m) / (L + W))


def side_terms(padded: np.ndarray, I0, J0, kx: int, ky: int, rest_m, d_m: float,
               level_tol_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(contact, level), each (n,) in [0, 1], of the windows starting at padded cells ``(I0, J0)``.

    The border is the ring of cells one cell outside the window. contact: the mean share of the item's
    side height that the border covers (walls and neighbours up to the item's top); level: the share of
    the border within ``level_tol_m`` of the item's top.
    """
    e = np.asarray(rest_m, dtype=np.float64)[:, None]
    ar_y, ar_x = np.arange(ky), np.arange(kx)
    border = np.concatenate([
        padded[I0[:, None] + ar_y, (J0 - 1)[:, None]],
        padded[I0[:, None] + ar_y, (J0 + kx)[:, None]],
        padded[(I0 - 1)[:, None], J0[:, None] + ar_x],
        padded[(I0 + ky)[:, None], J0[:, None] + ar_x],
    ], axis=1)
    contact = np.clip((border - e) / d_m, 0.0, 1.0).mean(axis=1)
    level = (np.abs(border - (e + d_m)) <= level_tol_m).mean(axis=1)
    return contact, level
