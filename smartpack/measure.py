"""Object measurement from the picker camera's depth frame (paper Algorithm 1)."""

from __future__ import annotations

from dataclasses import dataclass

# Error codes of the paper's Algorithm 1.
OK = 0
NO_FRAME = -1  # no usable depth frame
NO_OBJECT = -2  # no contour above A_min in the depth band
OUT_OF_FRAME = -3  # the object's contour touches the frame border


@dataclass(frozen=True)
class ObjectMeasurement:
    """The measured object, or an error code with a reason (falsy).

    Sizes in metres, angles in radians, positions in the picker camera frame (OpenCV axes) or in
    the object frame, as docs/conventions.md defines: ``w >= h`` are the footprint sides, ``phi`` the
    angle from camera +x to the ``w`` side (positive toward +y) in (-pi/2, pi/2], and ``(px, py)`` the
    pick point (the optical axis) in the object frame (x along ``w``, y along ``h``, origin at the
    footprint centre).
    """

    code: int
    reason: str = ""
    w_m: float = float("nan")
    h_m: float = float("nan")
    d_m: float = float("nan")
    phi_rad: float = float("nan")
    px_m: float = float("nan")
    py_m: float = float("nan")
    center_x_m: float = float("nan")
    """Footprint centre in the camera frame, at the object's bottom face."""
    center_y_m: float = float("nan")
    z_bottom_m: float = float("nan")
    """Depth of the object's bottom face from the lens."""

    def __bool__(self) -> bool:
        return self.code == OK

    @classmethod
    def failure(cls, code: int, reason: str) -> "ObjectMeasurement":
        return cls(code=code, reason=reason)
