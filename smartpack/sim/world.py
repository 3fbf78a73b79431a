"""A simulated container with the boxes placed in it, and a simulated operator who places them.

All poses are in the container frame (origin at a floor corner, x along L, y along W, z up).
Items are boxes; a cylinder is packed as its bounding box.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from smartpack.geometry import make_T, rot_z
from smartpack.heightmap import HeightMap, grid_shape
from smartpack.sim.scene import Box

_EPS = 1e-9  # boxes that only touch do not overlap


@dataclass(frozen=True)
class PlacedBox:
    """A box resting in the container: footprint ``sx x sy`` rotated by ``yaw_rad`` about z."""

    sx_m: float
    """Side along the box's own x (at yaw 0, along container x), metres."""
    sy_m: float
    sz_m: float
    """Vertical extent, metres."""
    x_m: float
    """Footprint centre, container frame, metres."""
    y_m: float
    z_bottom_m: float
    yaw_rad: float = 0.0
    name: str = ""

    @property
    def z_top_m(self) -> float:
        return self.z_bottom_m + self.sz_m

    @property
    def volume_m3(self) -> float:
        return self.sx_m * self.sy_m * self.sz_m

    def corners_xy(self) -> np.ndarray:
        """(4, 2) footprint corners, container frame, metres."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        hx, hy = self.sx_m / 2, self.sy_m / 2
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return local @ np.array([[c, s], [-s, c]]) + [self.x_m, self.y_m]

    def half_extents_xy(self) -> tuple[float, float]:
        """Half sides of the footprint's axis-aligned bounding box, metres."""
        c, s = abs(math.cos(self.yaw_rad)), abs(math.sin(self.yaw_rad))
        return (self.sx_m * c + self.sy_m * s) / 2, (self.sx_m * s + self.sy_m * c) / 2

    def to_shape(self) -> Box:
        T = make_T(rot_z(self.yaw_rad), np.array([self.x_m, self.y_m, self.z_bottom_m + self.sz_m / 2]))
        return Box((self.sx_m, self.sy_m, self.sz_m), T)


def footprints_overlap(a: PlacedBox, b: PlacedBox) -> bool:
    """True when the two footprints share interior area (separating-axis test)."""
    ca, cb = a.corners_xy(), b.corners_xy()
    for yaw in (a.yaw_rad, b.yaw_rad):
        for axis in (np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])):
            pa, pb = ca @ axis, cb @ axis
            if pa.max() <= pb.min() + _EPS or pb.max() <= pa.min() + _EPS:
                return False
    return True


def _clip(subject: np.ndarray, clipper: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the part of convex polygon ``subject`` inside convex ``clipper`` (CCW)."""
    out = subject
    for k in range(len(clipper)):
        a, b = clipper[k], clipper[(k + 1) % len(clipper)]
        if len(out) == 0:
            break
        inp, out = out, []
        side = (b[0] - a[0]) * (inp[:, 1] - a[1]) - (b[1] - a[1]) * (inp[:, 0] - a[0])
        for i in range(len(inp)):
            j = (i + 1) % len(inp)
            if side[i] >= 0:
                out.append(inp[i])
            if (side[i] >= 0) != (side[j] >= 0):
                t = side[i] / (side[i] - side[j])
                out.append(inp[i] + t * (inp[j] - inp[i]))
        out = np.array(out).reshape(-1, 2)
    return out


def _inside_hull(point: np.ndarray, points: np.ndarray, tol: float = 1e-9) -> bool:
    """True when ``point`` lies inside the convex hull of ``points`` (2-D), strictly by ``tol``."""
    if len(points) < 3:
        return False
    pts = sorted(map(tuple, np.round(points, 12)))

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        h: list = []
        for q in seq:
            while len(h) >= 2 and cross(h[-2], h[-1], q) <= 0:
                h.pop()
            h.append(q)
        return h

    hull = half(pts)[:-1] + half(pts[::-1])[:-1]
    if len(hull) < 3:
        return False
    for k in range(len(hull)):
        a, b = hull[k], hull[(k + 1) % len(hull)]
        if cross(a, b, point) <= tol:
            return False
    return True


def crate_shapes(container_size_m: tuple[float, float, float], wall_m: float = 0.01) -> list[Box]:
    """Floor and four walls of a crate whose inside is ``container_size_m``, as thin boxes."""
    L, W, H = container_size_m
    I = np.eye(3)
    return [
        Box((L + 2 * wall_m, W + 2 * wall_m, wall_m), make_T(I, np.array([L / 2, W / 2, -wall_m / 2]))),
        Box((wall_m, W + 2 * wall_m, H), make_T(I, np.array([-wall_m / 2, W / 2, H / 2]))),
        Box((wall_m, W + 2 * wall_m, H), make_T(I, np.array([L + wall_m / 2, W / 2, H / 2]))),
        Box((L, wall_m, H), make_T(I, np.array([L / 2, -wall_m / 2, H / 2]))),
        Box((L, wall_m, H), make_T(I, np.array([L / 2, W + wall_m / 2, H / 2]))),
    ]


@dataclass
class World:
    """The container and the boxes in it, in placement order."""

    container_size_m: tuple[float, float, float]
    boxes: list[PlacedBox] = field(default_factory=list)

    def rest_height(self, box: PlacedBox) -> float:
        """Height the box comes to rest at: the highest top under its footprint, or the floor."""
        z = 0.0
        for other in self.boxes:
            if other.z_top_m > z and footprints_overlap(box, other):
                z = other.z_top_m
        return z

    def is_stable(self, box: PlacedBox, tol_m: float = 0.005) -> bool:
        """True when the box's centre lies over the convex hull of what it rests on (the floor counts).

        Supports are the boxes whose tops are within ``tol_m`` of the box's bottom.
        """
        if box.z_bottom_m <= tol_m:
            return True
        contact = []
        corners = box.corners_xy()
        for other in self.boxes:
            if abs(other.z_top_m - box.z_bottom_m) <= tol_m and footprints_overlap(box, other):
                contact.append(_clip(corners, other.corners_xy()))
        if not contact:
            return False
        return _inside_hull(np.array([box.x_m, box.y_m]), np.concatenate(contact))

    def add(self, box: PlacedBox) -> None:
        self.boxes.append(box)

    def standing(self, tol_m: float = 0.005) -> World:
        """The container with only the boxes that stand once every box that would tip has fallen, and
        taken along what rests on it: in placement order, a box stands when it is stable (``is_stable``)
        on the floor and the boxes that stand. The world keeps a box where it was put even where it would
        tip; this is the part of its packing that holds."""
        kept = World(self.container_size_m)
        for box in self.boxes:
            if kept.is_stable(box, tol_m):
                kept.add(box)
        return kept

    @property
    def volume_m3(self) -> float:
        return sum(b.volume_m3 for b in self.boxes)

    def occupancy(self) -> float:
        L, W, H = self.container_size_m
        return self.volume_m3 / (L * W * H)

    def shapes(self) -> list[Box]:
        """The crate and every box, for the D435 simulator (world frame = container frame)."""
        return crate_shapes(self.container_size_m) + [b.to_shape() for b in self.boxes]

    def heightmap(self, resolution_m: float) -> HeightMap:
        """The exact height map: each cell the highest top of any box that touches the cell's inside."""
        rows, cols = grid_shape(self.container_size_m, resolution_m)
        heights = np.zeros((rows, cols), np.float32)
        r = resolution_m
        for b in self.boxes:
            hx, hy = b.half_extents_xy()
            j0, j1 = max(int((b.x_m - hx) / r) - 1, 0), min(int((b.x_m + hx) / r) + 2, cols)
            i0, i1 = max(int((b.y_m - hy) / r) - 1, 0), min(int((b.y_m + hy) / r) + 2, rows)
            if j0 >= j1 or i0 >= i1:
                continue
            xc = (np.arange(j0, j1) + 0.5) * r - b.x_m
            yc = (np.arange(i0, i1) + 0.5) * r - b.y_m
            X, Y = np.meshgrid(xc, yc)
            c, s = math.cos(b.yaw_rad), math.sin(b.yaw_rad)
            grow = r / 2 * (abs(c) + abs(s))  # the cell square's half extent along the box's axes
            u, v = X * c + Y * s, -X * s + Y * c
            cover = (
                (np.abs(X) < hx + r / 2 - _EPS) & (np.abs(Y) < hy + r / 2 - _EPS)
                & (np.abs(u) < b.sx_m / 2 + grow - _EPS) & (np.abs(v) < b.sy_m / 2 + grow - _EPS)
            )
            window = heights[i0:i1, j0:j1]
            window[cover] = np.maximum(window[cover], b.z_top_m)
        return HeightMap(heights, resolution_m, tuple(self.container_size_m))


GROSS_ERRORS = ("offset", "turned", "elsewhere", "not_put")
"""The simulated operator's gross errors (issue 18): put 20-80 mm off, turned 90 degrees, put in
another spot, not put in."""


@dataclass(frozen=True)
class OperatorAction:
    """What the simulated operator did with one item."""

    box: PlacedBox | None
    """The box as it ends up, not yet added to the world; None when it was not put in."""
    mistake: str = ""
    """"" (the proposal, with the small error) or one of ``GROSS_ERRORS``."""


@dataclass(frozen=True)
class SimulatedOperator:
    """Places an item at the proposed pose plus a uniform error, as a person (or robot) would.

    The item drops onto whatever is highest under its footprint; the walls push it back inside. On
    request a share of placements are gross errors (``GROSS_ERRORS``, equally likely), so that the
    placement check is measured on real mistakes.
    """

    error_m: float = 0.003  # +-3 mm, the paper's manipulation error (section 5.2)
    error_rad: float = math.radians(3.0)  # +-3 deg (paper section 5.2)
    gross_error_share: float = 0.0  # share of placements that are gross errors; 0: none (the paper's operator)
    gross_offset_m: tuple[float, float] = (0.020, 0.080)  # "put 20-80 mm off" (issue 18)
    elsewhere_min_m: float = 0.100  # "another spot": at least this far from the proposal, beyond any offset

    def __post_init__(self) -> None:
        if not 0.0 <= self.gross_error_share <= 1.0:
            raise ValueError(
                f"simulated operator: expected a gross error share in [0, 1], got {self.gross_error_share}"
            )

    def place(
        self, world: World, sx_m: float, sy_m: float, sz_m: float, x_m: float, y_m: float, yaw_rad: float,
        rng: np.random.Generator, name: str = "",
    ) -> PlacedBox | None:
        """The box as it ends up, not yet added to ``world``; None when the operator did not put it in."""
        return self.act(world, sx_m, sy_m, sz_m, x_m, y_m, yaw_rad, rng, name).box

    def act(
        self, world: World, sx_m: float, sy_m: float, sz_m: float, x_m: float, y_m: float, yaw_rad: float,
        rng: np.random.Generator, name: str = "",
    ) -> OperatorAction:
        """``place``, saying which gross error (if any) was made.

        With ``gross_error_share`` 0 it draws from ``rng`` exactly as the operator without gross errors.
        """
        mistake = ""
        if self.gross_error_share > 0 and rng.uniform() < self.gross_error_share:
            mistake = GROSS_ERRORS[int(rng.integers(len(GROSS_ERRORS)))]
        L, W, _ = world.container_size_m
        if mistake == "not_put":
            return OperatorAction(None, mistake)
        if mistake == "offset":
            a, dist = rng.uniform(-math.pi, math.pi), rng.uniform(*self.gross_offset_m)
            x_m, y_m = x_m + dist * math.cos(a), y_m + dist * math.sin(a)
        elif mistake == "turned":
            yaw_rad += math.pi / 2
        elif mistake == "elsewhere":
            for _ in range(100):  # a spot far enough away exists in any container the item fits
                x, y = rng.uniform(0, L), rng.uniform(0, W)
                if math.hypot(x - x_m, y - y_m) >= self.elsewhere_min_m:
                    break
            x_m, y_m = x, y
        dx, dy = rng.uniform(-self.error_m, self.error_m, 2) if self.error_m > 0 else (0.0, 0.0)
        dyaw = rng.uniform(-self.error_rad, self.error_rad) if self.error_rad > 0 else 0.0
        box = PlacedBox(sx_m, sy_m, sz_m, x_m + dx, y_m + dy, 0.0, yaw_rad + dyaw, name)
        hx, hy = box.half_extents_xy()
        x = min(max(box.x_m, hx), L - hx) if 2 * hx <= L else L / 2
        y = min(max(box.y_m, hy), W - hy) if 2 * hy <= W else W / 2
        box = PlacedBox(sx_m, sy_m, sz_m, x, y, 0.0, box.yaw_rad, name)
        return OperatorAction(PlacedBox(sx_m, sy_m, sz_m, x, y, world.rest_height(box), box.yaw_rad, name), mistake)
