"""Auto-confirm: the station confirms by itself once the proposed item is seen in place, nothing
else (a hand, an arm) is over the container, and the scene has stayed still for a while.

Off by default (station.toml ``[placement_check] auto_confirm``). Fed with the container camera's
streamed frames while a proposal waits (the dashboard's live view), as height maps in the container
frame; the decision itself is then an ordinary Confirm, with its own capture and placement check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from smartpack.domain import Item, Placement
from smartpack.heightmap import HeightMap
from smartpack.placement_check import (
    PlacementCheck,
    PlacementObservation,
    check_placement,
    footprint_mask,
    wrap_angle,
)

STILL_M = 0.003  # the pose seen may wander this much between frames (the check's own noise) and count as still
STILL_RAD = math.radians(2.0)
HAND_RISE_M = 0.015  # a cell outside the item that rose this much since the plan is something else over the crate
HAND_AREA_M2 = 0.0004  # ...over at least 20 x 20 mm (a finger's width of rise is noise at the item's edges)
HAND_MARGIN_M = 0.020  # cells this close to the item's footprint belong to it (its edges, the check's error)


@dataclass
class StillWatch:
    """Watches one proposal: ``sample`` each new height map; True once the station may confirm.

    Args:
        planned: the proposal (container frame).
        planned_on: the height map it was planned on.
        config: the check's tolerances and ``still_s``.
        imagers_m: the container camera's imager positions (``placement_check.imager_positions``).
    """

    planned: Placement
    planned_on: HeightMap
    config: PlacementCheck
    imagers_m: np.ndarray | tuple = ()
    still_since_s: float | None = None
    """When the item was first seen in place with nothing else moving, seconds (None: not now)."""
    last: PlacementObservation | None = None
    """The pose seen in the last sample."""
    in_place: bool = False
    """The last sample saw the item where proposed with nothing else over the container (not yet still)."""

    def sample(self, t_s: float, hm: HeightMap) -> bool:
        """``hm``, captured at ``t_s`` seconds (any monotonic clock): True when the item has been seen in place,
        alone and still, for ``config.still_s``."""
        p = self.planned
        obs = check_placement(self.planned_on, hm, Item(p.w_m, p.h_m, p.d_m), p, self.config, self.imagers_m)
        moved = self.last is None or not _same_pose(self.last, obs)
        self.last = obs
        self.in_place = bool(obs) and not self.something_else(hm, obs)
        if not self.in_place:
            self.still_since_s = None
            return False
        if moved or self.still_since_s is None:
            self.still_since_s = t_s
        return t_s - self.still_since_s >= self.config.still_s

    def something_else(self, hm: HeightMap, obs: PlacementObservation) -> bool:
        """Something other than the item rose over the container since the plan (a hand, an arm)."""
        p, r = self.planned, hm.resolution_m
        margin = 2 * HAND_MARGIN_M
        item = footprint_mask(hm.shape, r, obs.x_m, obs.y_m, p.w_m + margin, p.h_m + margin, obs.yaw_rad)
        rose = ((hm.heights_m - self.planned_on.heights_m > HAND_RISE_M) & ~item).astype(np.uint8)
        rose = cv2.morphologyEx(rose, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))  # lone noisy cells
        return int(rose.sum()) * r * r >= HAND_AREA_M2


def _same_pose(a: PlacementObservation, b: PlacementObservation) -> bool:
    if not (a.found and b.found):
        return False
    turned = abs(wrap_angle(a.yaw_rad - b.yaw_rad, math.pi))
    moved = math.hypot(a.x_m - b.x_m, a.y_m - b.y_m)
    return moved <= STILL_M and turned <= STILL_RAD and abs(a.top_m - b.top_m) <= STILL_M
