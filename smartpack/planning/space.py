"""The free space a placement leaves: the largest open-topped empty box in the container after it.

Told nothing of what comes, the next item is any size; it fits only where some empty box holds it,
and the container closes at the first item that fits nowhere. So of two positions alike by the
other terms, the one that leaves the larger empty box keeps more of what may come placeable.
``largest_free_m3`` measures that box on a coarse copy of the height map (``lookahead.CoarseMap``:
cells the maximum of the fine cells they cover): for each of ``levels`` free heights
``f = H k / levels``, the largest rectangle of cells with at least ``f`` free above them, times
``f``. ``smart`` weighs its kept positions by it when ``SmartParams.w_space`` is not 0, an analysis
option that is off by default: at 2 it gains 2 points on the tuning set, and on the held-out sets
it gains on grocery goods and loses on large parcels (docs/benchmarks.md, "The free space a
placement leaves, tried").
"""

from __future__ import annotations

import math

import numpy as np


def covered(coarse: np.ndarray, cell_m: float, x_m: float, y_m: float, sx_m: float, sy_m: float,
            top_m: float) -> np.ndarray:
    """A copy of ``coarse`` ((rows, cols) heights, m, of ``cell_m`` cells from the container's origin
    corner) with every cell that the ``sx x sy`` footprint centred at (x, y) touches raised to ``top_m``
    (container frame, m; a cell partly covered holds no empty box of its size), clipped at the walls."""
    out = coarse.copy()
    j0 = max(int(math.floor((x_m - sx_m / 2) / cell_m + 1e-9)), 0)
    j1 = min(int(math.ceil((x_m + sx_m / 2) / cell_m - 1e-9)), out.shape[1])
    i0 = max(int(math.floor((y_m - sy_m / 2) / cell_m + 1e-9)), 0)
    i1 = min(int(math.ceil((y_m + sy_m / 2) / cell_m - 1e-9)), out.shape[0])
    block = out[i0:i1, j0:j1]
    np.maximum(block, top_m, out=block)
    return out


def largest_free_m3(maps: np.ndarray, cell_m: float, H_m: float, levels: int = 6) -> np.ndarray:
    """(n,) volume, m^3, of the largest open-topped empty box in each of ``maps`` (n, rows, cols) heights, m:
    the maximum over free heights ``f = H k / levels`` (k = 1..levels) of the largest rectangle of cells
    with ``H - height >= f`` (within 1 um: float32 heights of whole millimetres) times ``f``; the box's
    footprint is measured in whole cells. A map without cells holds no box."""
    maps = np.asarray(maps, dtype=np.float64)
    n, rows, cols = maps.shape
    if rows == 0 or cols == 0:
        return np.zeros(n)
    f = H_m * np.arange(1, levels + 1) / levels
    free = (H_m - maps)[:, None] >= f[None, :, None, None] - 1e-6  # (n, levels, rows, cols)
    # up[..., i, j]: free cells in a column ending at row i (the histogram of row i).
    up = np.zeros(free.shape, dtype=np.int32)
    run = np.zeros(free.shape[:2] + (cols,), dtype=np.int32)
    for i in range(rows):
        run = np.where(free[:, :, i], run + 1, 0)
        up[:, :, i] = run
    # Widest rectangles of each width w: the running minimum of w neighbouring columns' histograms.
    best = np.zeros(free.shape[:2], dtype=np.int64)
    low = up
    for w in range(1, cols + 1):
        if w > 1:
            low = np.minimum(low[..., :-1], up[..., w - 1 :])
        area = low.max(axis=(2, 3)) * w
        np.maximum(best, area, out=best)
        if not low.any():
            break
    return (best * cell_m * cell_m * f[None, :]).max(axis=1)
