"""The container's height map from the container camera's depth frame (paper Algorithm 2, steps 1-2).

The grid covers the container's inside only: row ``i`` spans ``y`` in ``[i r, (i + 1) r)`` and
column ``j`` spans ``x`` in ``[j r, (j + 1) r)`` of the container frame (origin at a floor corner,
x along the long side, z up), ``r`` the resolution. Everything outside the grid is wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from smartpack.geometry import DepthFrame, depth_to_points, transform_points


@dataclass(frozen=True)
class HeightMap:
    """Heights of the container's contents on a regular grid."""

    heights_m: np.ndarray
    """(rows, cols) float32 heights in metres above the container floor, container frame;
    rows along y, columns along x."""
    resolution_m: float
    """Cell side in metres."""
    container_size_m: tuple[float, float, float]
    """Inner (L, W, H_max) in metres; the grid covers L x W."""

    def __post_init__(self) -> None:
        h = self.heights_m
        if not isinstance(h, np.ndarray) or h.ndim != 2 or h.size == 0:
            got = f"shape {h.shape}" if isinstance(h, np.ndarray) else type(h).__name__
            raise ValueError(f"height map: expected a non-empty 2-D array of heights, got {got}")
        if not np.all(np.isfinite(h)):
            bad = np.argwhere(~np.isfinite(h))[0]
            raise ValueError(
                f"height map: expected finite heights, got {h[tuple(bad)]} at cell (row {bad[0]}, col {bad[1]})"
            )
        if not (self.resolution_m > 0 and math.isfinite(self.resolution_m)):
            raise ValueError(f"height map: expected a positive resolution, got {self.resolution_m}")
        L, W, H = self.container_size_m
        if not all(math.isfinite(v) and v > 0 for v in (L, W, H)):
            raise ValueError(f"height map: expected a positive container size, got {self.container_size_m}")
        expected = grid_shape(self.container_size_m, self.resolution_m)
        if h.shape != expected:
            raise ValueError(f"height map: expected shape {expected} for the container and resolution, got {h.shape}")

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights_m.shape

    @property
    def H_max_m(self) -> float:
        return self.container_size_m[2]


def grid_shape(container_size_m: tuple[float, float, float], resolution_m: float) -> tuple[int, int]:
    """(rows, cols) of the grid: whole cells only, so that no cell reaches beyond a wall."""
    L, W, _ = container_size_m
    return int(math.floor(W / resolution_m + 1e-6)), int(math.floor(L / resolution_m + 1e-6))


def fill_holes(values: np.ndarray, known: np.ndarray, max_iterations: int = 10_000) -> np.ndarray:
    """Fill unknown cells with the mean of their known 8-neighbours, ring by ring inward.

    Args:
        values: (rows, cols) float32; ignored where ``known`` is False.
        known: (rows, cols) bool.

    Returns:
        (rows, cols) float32 with every cell known. ValueError when nothing is known.
    """
    if not known.any():
        raise ValueError("height map: no depth points inside the container")
    v = np.where(known, values, 0.0).astype(np.float32)
    k = known.astype(np.float32)
    kernel = np.ones((3, 3), np.float32)
    for _ in range(max_iterations):
        missing = k == 0
        if not missing.any():
            return v
        s = cv2.filter2D(v * k, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        n = cv2.filter2D(k, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        grow = missing & (n > 0.5)
        v[grow] = s[grow] / n[grow]
        k[grow] = 1.0
    raise AssertionError("hole filling did not converge")  # pragma: no cover - bounded by grid size


def highest_point_grid(
    points_container: np.ndarray,
    container_size_m: tuple[float, float, float],
    resolution_m: float,
    wall_band_m: float,
) -> np.ndarray:
    """(rows, cols) float64 metres: the highest point in each cell, -inf where none falls.

    Points within ``wall_band_m`` of a wall, below -5 cm or over 0.5 m above ``H_max`` are dropped;
    heights below the floor read as the floor. ``points_container``: (N, 3) metres, container frame.
    """
    H = container_size_m[2]
    rows, cols = grid_shape(container_size_m, resolution_m)
    p = np.asarray(points_container, dtype=np.float64).reshape(-1, 3)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    band = max(wall_band_m, 0.0)
    inside = (
        (x >= band) & (x < cols * resolution_m - band) & (y >= band) & (y < rows * resolution_m - band)
        & (z > -0.05) & (z < H + 0.5) & np.isfinite(z)
    )
    x, y, z = x[inside], y[inside], np.clip(z[inside], 0.0, None)
    j = np.minimum((x / resolution_m).astype(np.int64), cols - 1)
    i = np.minimum((y / resolution_m).astype(np.int64), rows - 1)
    flat = np.full(rows * cols, -np.inf, np.float64)
    np.maximum.at(flat, i * cols + j, z)
    return flat.reshape(rows, cols)


def filled_grid(
    points_container: np.ndarray,
    container_size_m: tuple[float, float, float],
    resolution_m: float,
    wall_band_m: float = 0.010,
) -> np.ndarray:
    """(rows, cols) float32 metres: ``heightmap_from_points`` before its median and mean filters.

    The highest point per cell (``highest_point_grid``), its empty cells filled (``fill_grid``).
    """
    grid = highest_point_grid(points_container, container_size_m, resolution_m, wall_band_m)
    return fill_grid(grid, resolution_m, wall_band_m)


def fill_grid(grid: np.ndarray, resolution_m: float, wall_band_m: float = 0.010) -> np.ndarray:
    """(rows, cols) float32 metres: ``grid`` ((rows, cols) metres, -inf where no point fell) with every cell known.

    Empty cells inside the wall band are filled from their neighbours (``fill_holes``), and the band
    takes the nearest cell across it.
    """
    rows, cols = grid.shape
    band = max(wall_band_m, 0.0)
    known = np.isfinite(grid)
    # The band has no points by construction. Filled like any other hole, it would take the mean
    # of both sides of every edge that meets a wall, and a box in a corner would grow a ramp of
    # phantom height along both walls. Each band cell takes the nearest cell across the band.
    b = int(math.ceil(band / resolution_m - 1e-6))
    if 0 < b and 2 * b < min(rows, cols):
        inner = fill_holes(grid[b:-b, b:-b].astype(np.float32), known[b:-b, b:-b])
        return cv2.copyMakeBorder(inner, b, b, b, b, cv2.BORDER_REPLICATE)
    return fill_holes(grid.astype(np.float32), known)


def heightmap_from_grid(
    grid: np.ndarray, container_size_m: tuple[float, float, float], resolution_m: float, wall_band_m: float = 0.010,
) -> HeightMap:
    """The height map of a grid of highest points ((rows, cols) metres, -inf where none fell): its empty
    cells filled (``fill_grid``), then a 3x3 median and the paper's 3x3 mean (``heightmap_from_points``)."""
    filled = cv2.medianBlur(fill_grid(grid, resolution_m, wall_band_m), 3)
    filled = cv2.blur(filled, (3, 3), borderType=cv2.BORDER_REPLICATE)
    return HeightMap(np.clip(filled, 0.0, None).astype(np.float32), resolution_m, tuple(container_size_m))


def heightmap_from_points(
    points_container: np.ndarray,
    container_size_m: tuple[float, float, float],
    resolution_m: float,
    wall_band_m: float = 0.010,
) -> HeightMap:
    """Project container-frame points onto the grid (Algorithm 2, step 2).

    Each cell takes the highest point that falls in it (the surface an item would land on); points
    within ``wall_band_m`` of a wall are dropped (they are the walls' inner faces, which a camera
    near the middle sees); empty cells inside the band are filled from their neighbours, and the
    band takes the nearest cell across it (``fill_grid``); a 3x3 median removes isolated hot
    pixels and the paper's 3x3 mean filter smooths the rest.

    Args:
        points_container: (N, 3) metres, container frame.
        container_size_m: inner (L, W, H_max), metres.
        resolution_m: cell side, metres.
        wall_band_m: width of the band along each wall whose points are ignored.
    """
    grid = highest_point_grid(points_container, container_size_m, resolution_m, wall_band_m)
    return heightmap_from_grid(grid, container_size_m, resolution_m, wall_band_m)


def frame_grid(frame: DepthFrame, config, resolution_m: float | None = None, wall_band_m: float = 0.010) -> np.ndarray:
    """(rows, cols) float64 metres, container frame: the highest point of a container-camera frame in each
    cell, -inf where none falls (``highest_point_grid``); ValueError for a frame with no valid pixel.

    ``config`` and ``resolution_m`` as for ``build_heightmap``.
    """
    points_camera = depth_to_points(frame)
    if len(points_camera) == 0:
        raise ValueError("height map: the depth frame has no valid pixels")
    points_container = transform_points(config.container_camera.T, points_camera)
    res = config.planning.resolution_m if resolution_m is None else resolution_m
    return highest_point_grid(points_container, tuple(config.container.inner_size_m), res, wall_band_m)


def build_heightmap(frame: DepthFrame, config, resolution_m: float | None = None) -> HeightMap:
    """The height map of the container from one container-camera frame (Algorithm 2, steps 1-2).

    Args:
        frame: the container camera's depth frame.
        config: a ``StationConfig``; uses ``container_camera.T`` (T_container_camera),
            ``container.inner_size_m`` and ``planning.resolution_m``.
        resolution_m: overrides ``config.planning.resolution_m``.
    """
    res = config.planning.resolution_m if resolution_m is None else resolution_m
    return heightmap_from_grid(frame_grid(frame, config, res), tuple(config.container.inner_size_m), res)
