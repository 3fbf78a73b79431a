"""Simulated picker station: an object held by a suction picker over the upward-looking D435.

The picker camera's frame is the world frame here. The picker's lowest point (the suction cup,
holding the object's top face) is ``Z_picker`` from the lens on the optical axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from smartpack.geometry import make_T, rot_x, rot_y, rot_z
from smartpack.measure import pick_point_in_object, wrap_half_turn
from smartpack.sim.scene import Box, Cylinder, Shape


@dataclass(frozen=True)
class HeldObject:
    """Ground truth of an object held over the picker camera."""

    kind: str
    shape: str  # "box" or "cylinder"
    w_m: float
    """Footprint side along the object's own x (for a cylinder: the diameter)."""
    h_m: float
    d_m: float
    """Vertical extent as held."""
    yaw_rad: float
    """Angle from camera +x to the object's x side, positive toward +y."""
    center_x_m: float
    """Footprint centre in the camera frame."""
    center_y_m: float
    tilt_rad: tuple[float, float] = (0.0, 0.0)
    """Small swing of the held object about camera x and y."""

    def truth(self, phi_measured_rad: float | None = None) -> dict[str, float]:
        """Ground truth in the measurement's conventions (w >= h, phi in (-90, 90] deg).

        A square footprint has four equivalent angles and a round one any angle; then the one
        nearest ``phi_measured_rad`` is the truth, and (px, py) follow from it.
        """
        w, h, phi = self.w_m, self.h_m, self.yaw_rad
        if h > w:
            w, h, phi = h, w, phi + math.pi / 2
        if phi_measured_rad is None:
            phi = wrap_half_turn(phi)
        elif self.shape == "cylinder":
            phi = phi_measured_rad
        else:
            # The representation nearest the measured one: the object frame flips at +/-90 deg,
            # and (px, py) must be read in the same frame as the measurement's.
            period = math.pi / 2 if math.isclose(w, h) else math.pi
            phi = phi_measured_rad + math.remainder(phi - phi_measured_rad, period)
        px, py = pick_point_in_object(self.center_x_m, self.center_y_m, phi)
        return {"w_m": w, "h_m": h, "d_m": self.d_m, "phi_rad": phi, "px_m": px, "py_m": py}

    def shapes(self, z_picker_m: float) -> list[Shape]:
        """The object, its top face at ``z_picker_m`` from the lens, and the picker above it."""
        R_swing = rot_x(self.tilt_rad[0]) @ rot_y(self.tilt_rad[1])
        R = R_swing @ rot_z(self.yaw_rad)
        # Hang the object from the pick point (on the optical axis, at the top face); a swing
        # turns it about that point.
        pivot = np.array([0.0, 0.0, z_picker_m])
        center = pivot + R_swing @ np.array([self.center_x_m, self.center_y_m, -self.d_m / 2])
        if self.shape == "box":
            obj: Shape = Box((self.w_m, self.h_m, self.d_m), make_T(R, center))
        else:
            obj = Cylinder(self.w_m / 2, self.d_m, make_T(R, center))
        cup = Cylinder(0.015, 0.04, make_T(np.eye(3), [0.0, 0.0, z_picker_m + 0.02]))
        arm = Box((0.06, 0.06, 0.5), make_T(np.eye(3), [0.0, 0.0, z_picker_m + 0.29]))
        return [obj, cup, arm]


# Six beverage kinds, as the paper's Table 1 measured (sizes of common retail packs, mm).
BEVERAGES: dict[str, tuple[str, float, float, float]] = {
    "can 355 ml": ("cylinder", 66, 66, 122),
    "PET bottle 500 ml": ("cylinder", 65, 65, 205),
    "milk carton 1 l": ("box", 70, 70, 195),
    "juice carton 200 ml": ("box", 63, 40, 105),
    "6-can multipack": ("box", 200, 134, 122),
    "coffee 4-pack tray": ("box", 180, 92, 110),
}


def random_held_object(
    kind: str, rng: np.random.Generator, max_offset_m: float = 0.030, max_tilt_rad: float = 0.0
) -> HeldObject:
    """A beverage of ``kind`` at a random yaw and a random pick offset of at most ``max_offset_m``."""
    shape, w_mm, h_mm, d_mm = BEVERAGES[kind]
    r = max_offset_m * math.sqrt(rng.uniform())
    a = rng.uniform(-math.pi, math.pi)
    tilt = tuple(rng.uniform(-max_tilt_rad, max_tilt_rad, 2)) if max_tilt_rad > 0 else (0.0, 0.0)
    return HeldObject(
        kind=kind, shape=shape, w_m=w_mm / 1000, h_m=h_mm / 1000, d_m=d_mm / 1000,
        yaw_rad=float(rng.uniform(-math.pi / 2, math.pi / 2)),
        center_x_m=r * math.cos(a), center_y_m=r * math.sin(a), tilt_rad=tilt,
    )


def picker_station_shapes(held: HeldObject | None, z_picker_m: float) -> list[Shape]:
    """What the picker camera sees: the held object (if any), the picker, and the ceiling 2.6 m up."""
    ceiling = Box((8.0, 6.0, 0.05), make_T(np.eye(3), [0.0, 0.0, 2.625]))
    if held is not None:
        return [*held.shapes(z_picker_m), ceiling]
    cup = Cylinder(0.015, 0.04, make_T(np.eye(3), [0.0, 0.0, z_picker_m + 0.02]))
    arm = Box((0.06, 0.06, 0.5), make_T(np.eye(3), [0.0, 0.0, z_picker_m + 0.29]))
    return [cup, arm, ceiling]
