"""The station's domain types: what is planned for, and what a plan proposes.

This module imports nothing of the project, so that the configuration, the sources, the recorder,
the session and the planners can all share it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

INFEASIBLE_COST = 1_000_000.0  # eq. (1): the cost when A_f is empty


@dataclass(frozen=True)
class Item:
    """What the planner knows about the incoming item (from ``ObjectMeasurement``)."""

    w_m: float
    """Longer footprint side, metres."""
    h_m: float
    """Shorter footprint side, metres."""
    d_m: float
    """Vertical extent as held, metres."""
    phi_rad: float = 0.0
    """Measured orientation of the ``w`` side (picker camera frame), radians."""
    name: str = ""

    def __post_init__(self) -> None:
        for key in ("w_m", "h_m", "d_m"):
            v = getattr(self, key)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"item {self.name!r}: expected a positive finite {key}, got {v!r}")

    @classmethod
    def from_measurement(cls, m, name: str = "") -> Item:
        if not m:
            raise ValueError(f"item: cannot plan for a failed measurement (code {m.code}: {m.reason})")
        return cls(max(m.w_m, m.h_m), min(m.w_m, m.h_m), m.d_m, m.phi_rad, name)


@dataclass(frozen=True)
class Placement:
    """A proposed placement, or no feasible placement (falsy, with a reason)."""

    x_m: float = float("nan")
    """Footprint centre, container frame, metres."""
    y_m: float = float("nan")
    yaw_rad: float = float("nan")
    """Angle from container +x to the item's ``w`` side."""
    h_thres_m: float = float("nan")
    """The height the item is planned to rest above (quantised for eq. 1 planners)."""
    cost: float = INFEASIBLE_COST
    w_m: float = float("nan")
    h_m: float = float("nan")
    d_m: float = float("nan")
    reason: str = ""
    decision_s: float = 0.0
    planner: str = ""
    knowledge: str = "none"
    """What the planner was told of the goods to come: "none", "assortment" or "order" (``smart``'s lookahead)."""
    rollouts: int = 0
    """Rollouts of sampled futures the decision ran (0: greedy)."""

    def __bool__(self) -> bool:
        return not self.reason

    @property
    def footprint_m(self) -> tuple[float, float]:
        """(along x, along y) sides of the footprint, metres."""
        if abs(math.sin(self.yaw_rad)) > 0.5:
            return self.h_m, self.w_m
        return self.w_m, self.h_m

    @classmethod
    def none(cls, reason: str, item: Item | None = None, planner: str = "") -> Placement:
        if item is None:
            return cls(reason=reason, planner=planner)
        return cls(reason=reason, w_m=item.w_m, h_m=item.h_m, d_m=item.d_m, planner=planner)


@dataclass(frozen=True)
class PlacedItem:
    """An item the operator confirmed, at its planned pose (container frame, metres, radians)."""

    step: int
    name: str
    w_m: float
    h_m: float
    d_m: float
    x_m: float
    y_m: float
    z_bottom_m: float
    yaw_rad: float

    @property
    def volume_m3(self) -> float:
        return self.w_m * self.h_m * self.d_m

    @classmethod
    def at(cls, placement: Placement, step: int, name: str) -> PlacedItem:
        """The item of ``step`` placed where ``placement`` proposed (resting on its ``h_thres_m``)."""
        p = placement
        return cls(step, name, p.w_m, p.h_m, p.d_m, p.x_m, p.y_m, p.h_thres_m, p.yaw_rad)
