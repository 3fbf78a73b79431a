"""The paper's feasibility (A_f), segments (B_i, b_i) and cost (eq. 1) on a height map.

A footprint of ``w x h`` metres at yaw 0 (``w`` along container x) or 90 deg (``w`` along y),
grown by the margin on every side, covers ``kx x ky`` whole cells. Window ``(i, j)`` is the
footprint whose grown extent starts at the low corner of cell ``(i, j)``; its sliding-window
maximum ``M[i, j]`` is the lowest height above which the grown footprint is clear of everything,
so ``A_f(h_thres) = {(i, j) : M[i, j] <= h_thres}``. Windows reaching past a wall do not exist:
cells outside the container are walls.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from smartpack.domain import Item
from smartpack.heightmap import HeightMap


@dataclass(frozen=True)
class Eq1:
    """Parameters of eq. (1); defaults say where they come from."""

    k1: float = 1000.0  # K1 = 1000 (paper eq. 1), per mm of h_thres
    k2: float = 1.0  # K2 = 1 (paper eq. 1), per mm of distance
    h_quantum_m: float = 0.010  # h_thres quantised to 10 mm (paper section 5.2)
    walls: bool = True  # the home corner's walls x=0, y=0 count as segments (docs/planning.md); False: literal
    segment_min_m: float = 0.010  # cells higher than this are placed objects (one h quantum)


def quantise_up(h_m: np.ndarray | float, quantum_m: float) -> np.ndarray:
    """Smallest multiple of the quantum at or above ``h_m`` (a 0.5 mm tolerance absorbs float noise)."""
    return np.ceil((np.asarray(h_m, dtype=np.float64) - 0.0005) / quantum_m) * quantum_m + 0.0


def footprint_cells(side_m: float, margin_m: float, resolution_m: float) -> int:
    """Whole cells covered by a side grown by the margin at both ends."""
    return max(int(math.ceil((side_m + 2 * margin_m) / resolution_m - 1e-6)), 1)


def window_max(heights_m: np.ndarray, kx: int, ky: int) -> np.ndarray:
    """(rows - ky + 1, cols - kx + 1) maximum of every ``ky x kx`` window, indexed by its low corner.

    Empty (0-size) when the window does not fit. Uses a morphological dilation (van Herk/Gil-Werman
    in OpenCV: cost independent of the window size).
    """
    rows, cols = heights_m.shape
    if kx > cols or ky > rows:
        return np.zeros((max(rows - ky + 1, 0), max(cols - kx + 1, 0)), np.float32)
    dil = cv2.dilate(heights_m.astype(np.float32, copy=False), _ones(ky, kx), anchor=(0, 0),
                     borderType=cv2.BORDER_REPLICATE)
    return dil[: rows - ky + 1, : cols - kx + 1]


@functools.lru_cache(maxsize=256)
def _ones(rows: int, cols: int) -> np.ndarray:
    """The (rows, cols) all-ones kernel of ``window_max`` (read only: it is shared)."""
    k = np.ones((rows, cols), np.uint8)
    k.flags.writeable = False
    return k


def window_sum(values: np.ndarray, kx: int, ky: int) -> np.ndarray:
    """(rows - ky + 1, cols - kx + 1) sum of every ``ky x kx`` window, indexed by its low corner."""
    S = integral(values)
    return S[ky:, kx:] - S[:-ky, kx:] - S[ky:, :-kx] + S[:-ky, :-kx]


def integral(values: np.ndarray) -> np.ndarray:
    """(rows + 1, cols + 1) float64 integral image of a (rows, cols) array, for ``rect_sum``."""
    return cv2.integral(np.ascontiguousarray(values, dtype=np.float64), sdepth=cv2.CV_64F)


def rect_sum(S: np.ndarray, i0, j0, kx: int, ky: int) -> np.ndarray:
    """(n,) sums over the ``ky x kx`` (rows x cols) rectangles whose low corners are rows ``i0``,
    columns ``j0`` ((n,) int arrays), from ``S = integral(values)``."""
    return range_sum(S, i0, i0 + ky, j0, j0 + kx)


def range_sum(S: np.ndarray, i0, i1, j0, j1) -> np.ndarray:
    """(n,) sums over rows ``[i0, i1)`` x columns ``[j0, j1)`` ((n,) int arrays), from ``S = integral(values)``."""
    return S[i1, j1] - S[i0, j1] - S[i1, j0] + S[i0, j0]


@dataclass(frozen=True)
class Orientation:
    """One yaw of the item on the grid: footprint cells and where windows put the item's centre."""

    yaw_rad: float
    sx_m: float
    """Item side along container x, metres (without margin)."""
    sy_m: float
    kx: int
    ky: int
    M: np.ndarray
    """(rows - ky + 1, cols - kx + 1) window maxima, metres."""

    def centres(self, hm: HeightMap, margin_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Item centres (x per column (cols - kx + 1,), y per row) of the windows, metres.

        The grown footprint starts at the window's low edge; a window touching the far wall is
        pushed against that wall instead, so an item fits snugly on both sides of the container.
        """
        r = hm.resolution_m
        L, W, _ = hm.container_size_m
        gx, gy = self.sx_m + 2 * margin_m, self.sy_m + 2 * margin_m
        nx, ny = self.M.shape[1], self.M.shape[0]
        x = np.arange(nx) * r + gx / 2
        y = np.arange(ny) * r + gy / 2
        if nx:
            x[-1] = min(L, hm.shape[1] * r) - gx / 2
        if ny:
            y[-1] = min(W, hm.shape[0] * r) - gy / 2
        return x, y


def footprints(item: Item, margin_m: float, resolution_m: float, yaws: str = "axis") -> list[tuple]:
    """``(yaw_rad, side along x, side along y, kx, ky)`` of each yaw the item is tried at.

    ``yaws="axis"``: 0 and 90 deg in the container frame (the operator turns the item);
    ``"zero"``: only 0 deg. A square footprint is tried once. Sides in metres, ``kx, ky`` in cells.
    """
    options = [(0.0, item.w_m, item.h_m)]
    if yaws == "axis" and abs(item.w_m - item.h_m) > 1e-9:
        options.append((math.pi / 2, item.h_m, item.w_m))
    elif yaws not in ("axis", "zero"):
        raise ValueError(f"planner: unknown yaw set {yaws!r} (expected 'axis' or 'zero')")
    return [
        (yaw, sx, sy, footprint_cells(sx, margin_m, resolution_m), footprint_cells(sy, margin_m, resolution_m))
        for yaw, sx, sy in options
    ]


def orientations(hm: HeightMap, item: Item, margin_m: float, yaws: str = "axis") -> list[Orientation]:
    """The item's footprints on the grid (``footprints``), with their window maxima."""
    return [
        Orientation(yaw, sx, sy, kx, ky, window_max(hm.heights_m, kx, ky))
        for yaw, sx, sy, kx, ky in footprints(item, margin_m, hm.resolution_m, yaws)
    ]


@dataclass(frozen=True)
class Segments:
    """The segments B_i of placed objects and their centres of mass b_i."""

    centres_m: np.ndarray
    """(n, 2) b_i (x, y), container frame, metres."""
    labels: np.ndarray
    """(rows, cols) int32 segment index + 1 per cell, 0 on the empty floor."""


def segments(hm: HeightMap, min_height_m: float = 0.010) -> Segments:
    """B_i: 8-connected regions of cells higher than ``min_height_m`` (placed objects)."""
    mask = (hm.heights_m > min_height_m).astype(np.uint8)
    n, labels, _, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    centres = (centroids[1:] + 0.5) * hm.resolution_m  # cell (col, row) -> (x, y)
    return Segments(centres.reshape(-1, 2), labels)


def distance_term_m(x_m: np.ndarray, y_m: np.ndarray, segs: Segments, walls: bool) -> np.ndarray:
    """sum_i dist(p, b_i) in metres, broadcast over ``x_m`` and ``y_m``.

    With ``walls``, the walls at x = 0 and y = 0 (the home corner) are two more segments, their
    distance the distance to the wall.
    """
    x, y = np.asarray(x_m, dtype=np.float64), np.asarray(y_m, dtype=np.float64)
    total = np.zeros(np.broadcast(x, y).shape)
    for bx, by in segs.centres_m:
        total = total + np.hypot(x - bx, y - by)
    if walls:
        total = total + x + y
    return total


def eq1_cost(h_thres_m, x_m, y_m, segs: Segments, eq: Eq1) -> np.ndarray:
    """eq. (1) for feasible candidates: K1 * h_thres + K2 * sum dist(p, b_i), lengths in mm."""
    return eq.k1 * np.asarray(h_thres_m) * 1e3 + eq.k2 * distance_term_m(x_m, y_m, segs, eq.walls) * 1e3
