"""Did the item go where it was proposed? Its pose seen in the container's height maps.

The item that appeared is the set of cells that rose between the height map the plan was made on
and the one captured after the operator placed it: every cell under a new box rises by at least the
box's height ``d``. OpenCV's contours and ``minAreaRect`` on that rise mask give the region and
candidate yaws; the item's known footprint is fitted to it, less the floor the item hides from the
camera's imagers, which the height map fills with the item's top (``_place``). Poses are in the
container frame (origin at the front-left floor corner, x to the operator's right, y away from the
operator, z up: docs/conventions.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from smartpack.domain import Item, Placement
from smartpack.heightmap import HeightMap


@dataclass(frozen=True)
class PlacementCheck:
    """Tolerances of the placement check (station.toml ``[placement_check]``).

    The operator's own error is +-3 mm and +-3 degrees (paper section 5.2); the tolerances leave room
    for that and for the check's own error on the simulated D435 (its worst on the tuning placements
    of benchmarks/bench_check.py; docs/benchmarks.md, "Placement check"), and stay below the
    smallest gross error the check must find (20 mm off, issue 18).
    """

    # On the tuning placements the +-3 mm / +-3 deg ones were seen at most 7 mm, 5 degrees and 5 mm (top)
    # from their proposal (the operator's error plus the check's own, worst 5.3 mm and 3.6 degrees).
    offset_m: float = 0.012  # above 7 mm seen; a 20 mm gross offset is still found with the check's 5 mm error
    yaw_rad: float = math.radians(10.0)  # above 5 degrees seen; a turn is 90
    top_m: float = 0.010  # above 5 mm seen (the measured d adds a few); lying on another face: more
    # Confirm by itself when the item is seen in place, nothing else is over the crate and the scene stays
    # still for still_s (smartpack/auto_confirm.py; the dashboard's streamed container frames).
    auto_confirm: bool = False
    still_s: float = 2.0  # auto_confirm: how long the scene must stay still, seconds


@dataclass(frozen=True)
class PlacementObservation:
    """The placed item as seen, compared with the proposal; falsy unless it is where proposed."""

    found: bool
    """A new item the size of the proposed one appeared."""
    ok: bool
    """Found, and within every tolerance of the proposal."""
    x_m: float = math.nan
    """Observed footprint centre, container frame, metres (nan when not found)."""
    y_m: float = math.nan
    yaw_rad: float = math.nan
    """Observed angle from container +x to the item's ``w`` side, in (-pi/2, pi/2] (modulo pi/2 for
    a square footprint)."""
    top_m: float = math.nan
    """Observed top height above the container floor, metres."""
    offset_m: float = math.nan
    """Distance from the proposed footprint centre, metres."""
    yaw_error_rad: float = math.nan
    """Observed minus proposed yaw, in (-pi/2, pi/2] (modulo pi/2 for a square footprint)."""
    top_error_m: float = math.nan
    """Observed minus planned top height, metres."""
    reason: str = ""
    """For the operator: "placed as proposed", "placed 34 mm to the left, turned 90 degrees", "not found: ..."."""

    def __bool__(self) -> bool:
        return self.ok


MIN_AREA_SHARE = 0.4  # a change smaller than this share of the footprint is not the item (a hand, a bump)
SQUARE_M = 0.010  # sides closer than this: a square (turned 90 degrees it reaches <= 5 mm past its place)
YAW_SCAN_DEG = 6.0  # the yaw refinement's range: twice the operator's error (paper section 5.2)
OPEN_M = 0.006  # rises narrower than this are edge artefacts (flying pixels, 0-1 px fattening), not an item


def check_placement(
    before: HeightMap, after: HeightMap, item: Item, planned: Placement, config: PlacementCheck = PlacementCheck(),
    imagers_m: np.ndarray | tuple = (),
) -> PlacementObservation:
    """Find the item that appeared between two height maps and compare its pose with the proposal.

    Args:
        before: the height map the plan was made on (container frame).
        after: the height map captured after the operator placed the item; same grid as ``before``.
        item: the item's size as held: ``w_m`` the side at ``planned.yaw_rad``, ``h_m`` the other
            footprint side, ``d_m`` the vertical extent.
        planned: the proposal (``x_m``, ``y_m``: footprint centre, container frame; ``yaw_rad``).
        config: the tolerances.
        imagers_m: (k, 3) container-frame positions of the container camera's imagers, metres
            (``imager_positions``); without them the footprint is centred on what rose.
    """
    if before.shape != after.shape or not math.isclose(before.resolution_m, after.resolution_m):
        raise ValueError(f"placement check: expected two height maps of one grid, got {before.shape} at "
                         f"{before.resolution_m} m and {after.shape} at {after.resolution_m} m")
    if not all(math.isfinite(v) for v in (planned.x_m, planned.y_m, planned.yaw_rad)):
        raise ValueError(f"placement check: expected a proposed pose, got x {planned.x_m}, y {planned.y_m}, "
                         f"yaw {planned.yaw_rad}")
    r = after.resolution_m
    w, h, d = item.w_m, item.h_m, item.d_m
    rise = after.heights_m - before.heights_m
    mask = (rise > d / 2).astype(np.uint8)  # under a new box every cell rises by d or more
    k = max(int(round(OPEN_M / r)), 1) | 1
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    areas_m2 = [cv2.contourArea(c) * r * r for c in contours]
    if not contours or max(areas_m2) < MIN_AREA_SHARE * w * h:
        what = "nothing new in the container" if not contours else (
            f"nothing new the size of the item (the largest change covers {1e6 * max(areas_m2):.0f} mm^2 "
            f"of its {1e6 * w * h:.0f})")
        return PlacementObservation(False, False, reason=f"not found: {what}")
    contour = contours[int(np.argmax(areas_m2))]
    region = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(region, [contour], -1, 1, thickness=cv2.FILLED)
    inner = cv2.erode(region, np.ones((3, 3), np.uint8))  # off the edges, where the top is seen clearly
    top_m = float(np.median(after.heights_m[(inner if inner.any() else region).astype(bool)]))
    view = _View(np.asarray(imagers_m, np.float64).reshape(-1, 3), top_m, after.container_size_m[:2])
    x_m, y_m, yaw_rad = _footprint_pose(region & mask, r, w, h, view, planned.yaw_rad)
    planned_top_m = rest_height(before, planned.x_m, planned.y_m, w, h, planned.yaw_rad) + d
    period = math.pi / 2 if abs(w - h) < SQUARE_M else math.pi
    yaw_error = wrap_angle(yaw_rad - planned.yaw_rad, period)
    dx, dy = x_m - planned.x_m, y_m - planned.y_m
    offset = math.hypot(dx, dy)
    top_error = top_m - planned_top_m
    ok = offset <= config.offset_m and abs(yaw_error) <= config.yaw_rad and abs(top_error) <= config.top_m
    return PlacementObservation(
        True, ok, x_m, y_m, wrap_angle(yaw_rad, period), top_m, offset, yaw_error, top_error,
        "placed as proposed" if ok else _sentence(dx, dy, yaw_error, top_error, config),
    )


def wrap_angle(angle_rad: float, period_rad: float) -> float:
    """``angle_rad`` modulo ``period_rad``, in (-period/2, period/2]."""
    a = math.remainder(angle_rad, period_rad)
    return a + period_rad if a <= -period_rad / 2 + 1e-12 else a


def _footprint_pose(
    region: np.ndarray, r: float, w: float, h: float, view: _View, planned_yaw_rad: float,
) -> tuple[float, float, float]:
    """(x_m, y_m, yaw_rad of the ``w`` side) of the ``w`` x ``h`` footprint that best explains a rise region.

    Candidate yaws: ``minAreaRect``'s two axes (the region's outline) and the proposal's two. For each,
    ``_place`` puts the footprint; the one covering most of the region wins, and its yaw is refined
    within +-``YAW_SCAN_DEG``.
    """
    i, j = np.nonzero(region)
    pts = np.column_stack([(j + 0.5) * r, (i + 0.5) * r])  # cell centres, (x, y) metres

    def rect_yaw(p: np.ndarray) -> float:
        (_, _), (a, b), angle = cv2.minAreaRect(p.astype(np.float32))
        yaw = math.radians(angle)  # of the side of length a
        return yaw if abs(a - w) + abs(b - h) <= abs(a - h) + abs(b - w) else yaw + math.pi / 2

    best = None
    base = rect_yaw(pts)
    for yaw in (base, base + math.pi / 2, planned_yaw_rad, planned_yaw_rad + math.pi / 2):
        x, y, covered = _place(pts, r, w, h, view, yaw)
        if best is None or covered > best[2]:
            best = (x, y, covered, yaw)
    # Refine the yaw: the footprint covers most of the region over a range of yaws (all of them
    # where the region is larger than the item); the middle of that range.
    yaws = best[3] + np.radians(np.arange(-YAW_SCAN_DEG, YAW_SCAN_DEG + 1e-9, 0.5))
    covered = np.array([_place(pts, r, w, h, view, a)[2] for a in yaws])
    yaw = float(np.mean(yaws[covered >= covered.max() - 0.002 * w * h / (r * r)]))
    x, y, _ = _place(pts, r, w, h, view, yaw)
    return x, y, yaw


@dataclass(frozen=True)
class _View:
    """What decides where the height map fills hidden floor with the item's top."""

    imagers_m: np.ndarray
    """(k, 3) container-frame positions of the imagers, metres."""
    top_m: float
    """The item's top height, metres."""
    container_xy_m: tuple[float, float]
    """Inner L x W, metres: a hidden strip ends at the wall."""

    def hidden_m(self, edge_xy: np.ndarray, outward: np.ndarray) -> float:
        """Length of the floor strip beyond an edge point, along ``outward`` (unit), that an imager
        cannot see past the item's top; 0 where every imager lies beyond the edge."""
        if len(self.imagers_m) == 0:
            return 0.0
        t = self.top_m
        behind = (edge_xy - self.imagers_m[:, :2]) @ outward  # > 0: the imager looks across the edge outward
        strip = float(np.max(np.maximum(behind, 0.0) * t / np.maximum(self.imagers_m[:, 2] - t, 1e-3)))
        to_wall = [((size if u > 0 else 0.0) - e) / u for e, u, size in zip(edge_xy, outward, self.container_xy_m)
                   if abs(u) > 1e-9]
        return max(min([strip, *to_wall]), 0.0)


def _place(pts: np.ndarray, r: float, w: float, h: float, view: _View, yaw: float) -> tuple[float, float, int]:
    """The footprint centre at ``yaw`` for rise cells ``pts`` ((N, 2) metres), and how many it covers.

    Along each footprint axis the region's extent is taken where it is at least half the item wide
    (a spur between neighbours is not the item), less the edge cells the item only partly covers
    (each cell takes its highest point). Where that extent is longer than the item's side, the
    excess is floor the imagers could not see past the item (it has no depth, and filling that
    hole from its border continues the item's top into it): it is cut from the two ends in
    proportion to the strips hidden beyond them (``_View.hidden_m``).
    """
    axes = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])  # rows: w side, h side
    centre = pts.mean(axis=0)
    local = (pts - centre) @ axes.T  # (N, 2): along w, along h
    mid = np.zeros(2)
    for k, (side, across) in enumerate(((w, h), (h, w))):
        bins = np.floor(local[:, k] / r).astype(np.int64)
        full = np.nonzero(np.bincount(bins - bins.min()) >= 0.5 * across / r)[0]
        if len(full) == 0:
            mid[k] = np.median(local[:, k])
            continue
        # The extent between cell edges, less the edge cells the item only partly covers.
        lo, hi = (full[0] + bins.min() + 1) * r, (full[-1] + bins.min()) * r
        excess = (hi - lo) - side
        if excess > 0:
            beyond_lo = view.hidden_m(centre + lo * axes[k], -axes[k])
            beyond_hi = view.hidden_m(centre + hi * axes[k], axes[k])
            share_lo = beyond_lo / (beyond_lo + beyond_hi) if beyond_lo + beyond_hi > 0 else 0.5
            lo, hi = lo + excess * share_lo, hi - excess * (1.0 - share_lo)
        mid[k] = (lo + hi) / 2
    covered = int(np.count_nonzero((np.abs(local[:, 0] - mid[0]) <= w / 2) & (np.abs(local[:, 1] - mid[1]) <= h / 2)))
    x, y = centre + mid @ axes
    return float(x), float(y), covered


def imager_positions(T_container_camera: np.ndarray, baseline_m: float) -> np.ndarray:
    """(2, 3) container-frame positions of a D435's two imagers, metres: the depth origin (left
    imager) and the right imager ``baseline_m`` along the camera's +x."""
    T = np.asarray(T_container_camera, np.float64)
    return np.array([T[:3, 3], T[:3, 3] + baseline_m * T[:3, 0]])


def footprint_mask(shape: tuple[int, int], resolution_m: float, x_m: float, y_m: float, w_m: float, h_m: float,
                   yaw_rad: float) -> np.ndarray:
    """(rows, cols) bool: the cells whose centres lie inside the footprint (``w`` side at ``yaw_rad``)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rows, cols = shape
    X, Y = np.meshgrid((np.arange(cols) + 0.5) * resolution_m - x_m, (np.arange(rows) + 0.5) * resolution_m - y_m)
    u, v = X * c + Y * s, -X * s + Y * c  # along the w side, along the h side
    return (np.abs(u) <= w_m / 2) & (np.abs(v) <= h_m / 2)


def rest_height(hm: HeightMap, x_m: float, y_m: float, w_m: float, h_m: float, yaw_rad: float) -> float:
    """The highest height under a footprint: where a box put there comes to rest (0 outside the map)."""
    cells = footprint_mask(hm.shape, hm.resolution_m, x_m, y_m, w_m, h_m, yaw_rad)
    return float(hm.heights_m[cells].max()) if cells.any() else 0.0


def _sentence(dx_m: float, dy_m: float, yaw_error_rad: float, top_error_m: float, config: PlacementCheck) -> str:
    """What differs from the proposal, in the operator's terms (left/right along x, front/back along y)."""
    parts = []
    if math.hypot(dx_m, dy_m) > config.offset_m:
        sides = []
        for delta, neg, pos in ((dx_m, "to the left", "to the right"), (dy_m, "toward the front", "toward the back")):
            if abs(delta) >= max(0.25 * math.hypot(dx_m, dy_m), 0.0005):
                sides.append(f"{1e3 * abs(delta):.0f} mm {neg if delta < 0 else pos}")
        parts.append("placed " + " and ".join(sides))
    if abs(yaw_error_rad) > config.yaw_rad:
        parts.append(f"turned {abs(math.degrees(yaw_error_rad)):.0f} degrees")
    if abs(top_error_m) > config.top_m:
        parts.append(f"its top {1e3 * abs(top_error_m):.0f} mm {'higher' if top_error_m > 0 else 'lower'} than planned")
    return ", ".join(parts)
