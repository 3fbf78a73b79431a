"""What the dashboard draws, as plain arrays: clouds colored by height, outlines, the height map.

Pure numpy/OpenCV (no viser), so it is tested without a browser. World frame of the 3D scene =
the container frame (metres, z up); the picker station stands beside the container.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from smartpack.geometry import DepthFrame, Intrinsics, depth_to_points, invert_T, make_T, project, transform_points
from smartpack.heightmap import HeightMap
from smartpack.measure import ObjectMeasurement
from smartpack.station import StationConfig

# Where the upward-looking picker camera stands in the scene: beside the container's +x end.
PICKER_OFFSET_M = 0.45
MAX_POINTS = 150_000  # per camera: keeps viser's float16 stream at 15-30 Hz on loopback
STREAM_POINTS = 30_000  # per camera and live-view update: ~0.3 MB a cloud, 10 a second to a software-WebGL page
CLOUD_WIDTH_PX = 640  # the dashboard's clouds come from frames decimated to this width: 4x fewer points to build


def T_world_picker(config: StationConfig) -> np.ndarray:
    """(4, 4) pose of the picker camera in the scene: looking up (+z), beside the container."""
    L, W, _ = config.container.inner_size_m
    return make_T(np.eye(3), np.array([L + PICKER_OFFSET_M, W / 2, 0.0]))


# The page a new client's view is framed for: viser's default vertical field of view, on a 1400 x 900
# page whose right 420 px the panel covers.
VIEW_FOV_RAD = math.radians(75.0)
VIEW_PAGE_PX = (1400, 900)
VIEW_LEFT_OF_PANEL_PX = 980


def default_camera_pose(config: StationConfig) -> tuple[np.ndarray, np.ndarray]:
    """(3,) position and (3,) look-at point of a new client's camera, in the scene (container frame, metres).

    Over the crate's front strip, toward its +x end: a line of sight from a point over the crate's
    footprint to any point inside never crosses a wall, so no wall hides an item however low and
    however close to it (from the operator's side of the front wall, y = 0, an item 30 mm tall within
    about 10 cm of it was hidden). As low as holds the whole crate in view left of the panel, so the
    crate, where the operator places the item, fills most of it; turned 10 degrees toward +x to keep
    the crate clear of the panel. With a staging shelf, higher where needed, until every slot's outline
    and its label's anchor are in view too (a second row of slots lies behind the first); where no
    height up to 4 crate lengths above the rim shows them all, the crate's own view. The held item is
    in the panel's picker image, and in the 3D scene beside the crate (zoom out).
    """
    L, W, H = config.container.inner_size_m
    shelf = [point for node in shelf_nodes(config, ()).values() for point in _outline_points(node)]

    def pose(rise: float) -> tuple[np.ndarray, np.ndarray]:  # rise: height above the rim, in crate lengths
        position = np.array([0.78 * L, 0.1 * W, H + rise * max(L, W)])
        ahead_m = 0.6 * W - position[1]
        return position, np.array([position[0] + ahead_m * math.tan(math.radians(10.0)), 0.6 * W, 0.0])

    return next((p for p in map(pose, np.arange(0.8, 4.0, 0.05)) if in_view(*p, shelf)), pose(0.8))


def _outline_points(node) -> np.ndarray:
    """(N, 3): a slot's four outline corners as drawn (``shelf_slot_segments``); any other node's position."""
    if node.kind != "slot":
        return np.asarray([node.position], float)
    return np.asarray(node.position, float) + shelf_slot_segments(node.size_m)[:, 0]


def in_view(position: np.ndarray, look_at: np.ndarray, points) -> bool:
    """Whether all ``points`` ((N, 3), scene frame, metres) project into the page left of the panel from
    a camera at ``position`` looking at ``look_at`` (+z up; ``VIEW_*``)."""
    points = np.asarray(points, float).reshape(-1, 3)
    forward = (look_at - position) / np.linalg.norm(look_at - position)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = points - position
    x, y, z = rel @ right, rel @ up, rel @ forward
    if (z <= 0).any():
        return False
    width, height = VIEW_PAGE_PX
    f = height / 2 / math.tan(VIEW_FOV_RAD / 2)
    u, v = width / 2 + f * x / z, height / 2 - f * y / z
    return bool(((u > 0) & (u < VIEW_LEFT_OF_PANEL_PX) & (v > 0) & (v < height)).all())


_TURBO_RGB = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_TURBO)[:, 0, ::-1].copy()


TURBO_FLOOR = 30  # the colour of the lowest height: TURBO's medium blue, not its near-black violet


def colors_by_height(z_m: np.ndarray, lo_m: float, hi_m: float) -> np.ndarray:
    """(N, 3) uint8 TURBO colors of heights ``z_m`` scaled from ``lo_m`` (blue) to ``hi_m`` (red).

    From TURBO_FLOOR up: the floor is a medium blue, so the proposal's outline (white and black)
    and magenta stand out on every height's colour."""
    span = 255 - TURBO_FLOOR
    t = np.clip((np.asarray(z_m, np.float32) - lo_m) * np.float32(span / max(hi_m - lo_m, 1e-6)), 0, span)
    return _TURBO_RGB[t.astype(np.uint8) + TURBO_FLOOR]


def _thin(points: np.ndarray, max_points: int) -> np.ndarray:
    if len(points) <= max_points:
        return points
    step = math.ceil(len(points) / max_points)
    return points[::step]


def decimated(frame: DepthFrame, max_width_px: int) -> DepthFrame:
    """``frame`` with every k-th pixel of every k-th row, k the least that makes it at most
    ``max_width_px`` wide; intrinsics to match (pixel centres at integers). No copy when k = 1."""
    k = math.ceil(frame.intrinsics.width / max_width_px)
    if k <= 1:
        return frame
    raw = np.ascontiguousarray(frame.depth_raw[::k, ::k])
    K = frame.intrinsics
    intrinsics = Intrinsics(raw.shape[1], raw.shape[0], K.fx / k, K.fy / k, K.ppx / k, K.ppy / k)
    return DepthFrame(raw, intrinsics, frame.depth_scale_m, frame.timestamp_s, frame.serial, frame.frame_number)


def container_roi(frame: DepthFrame, config: StationConfig, margin_m: float = 0.05) -> tuple[int, int, int, int]:
    """(u0, v0, u1, v1): the container camera's pixel window that sees the container and its rim."""
    L, W, H = config.container.inner_size_m
    m = margin_m
    corners = np.array([[x, y, z] for x in (-m, L + m) for y in (-m, W + m) for z in (0.0, H + 3 * m)])
    cam = transform_points(invert_T(config.container_camera.T), corners)
    K = frame.intrinsics
    if np.any(cam[:, 2] <= 0.05):
        return 0, 0, K.width, K.height
    uv = project(K, cam)
    u0, v0 = np.clip(np.floor(uv.min(axis=0)), 0, [K.width, K.height]).astype(int)
    u1, v1 = np.clip(np.ceil(uv.max(axis=0)) + 1, 0, [K.width, K.height]).astype(int)
    return int(u0), int(v0), int(u1), int(v1)


def container_cloud(frame: DepthFrame, config: StationConfig, max_points: int | None = None):
    """(N, 3) points in the container frame around the container, and (N, 3) colors by height, shaded.

    Shaded as under a light from above (``surface_shade``): a carton's side, whose points climb
    the height colours as the floor's never do, is dark beside its lit top and the lit floor, so it
    does not read as a ramp of free floor."""
    L, W, H = config.container.inner_size_m
    roi = container_roi(frame, config)
    T = config.container_camera.T
    u0, v0, u1, v1 = roi
    raw = frame.depth_raw[v0:v1, u0:u1]
    # Every pixel's container-frame point, float32 on the whole window (the live view does this ten
    # times a second): the ray of each pixel, rotated into the container frame once per window
    # (``_container_rays``), times its depth, plus the camera's position.
    z = raw.astype(np.float32) * np.float32(frame.depth_scale_m)
    x, y, h = (ray * z + np.float32(t) for ray, t in zip(_container_rays(frame.intrinsics, roi, T.tobytes()), T[:3, 3]))
    keep = (raw > 0) & (x > -0.05) & (x < L + 0.05) & (y > -0.05) & (y < W + 0.05) & (h > -0.03) & (h < H + 0.15)
    shade = surface_shade(frame, roi, T[:3, :3].T @ np.array([0.0, 0.0, 1.0]))
    pts = np.column_stack([x[keep], y[keep], h[keep]])
    pts, shade = _thin(pts, max_points or MAX_POINTS), _thin(shade[keep], max_points or MAX_POINTS)
    rgb = colors_by_height(pts[:, 2], 0.0, H).astype(np.float32) * shade[:, None]
    return pts, rgb.astype(np.uint8)


@functools.lru_cache(maxsize=8)
def _container_rays(K: Intrinsics, roi: tuple[int, int, int, int], T_bytes: bytes) -> np.ndarray:
    """(3, v1 - v0, u1 - u0) float32: for each pixel of ``roi``, the container-frame offset (x, y, z) from
    the camera of its point per metre of depth (``R @ ((u - ppx) / fx, (v - ppy) / fy, 1)``)."""
    u0, v0, u1, v1 = roi
    R = np.frombuffer(T_bytes).reshape(4, 4)[:3, :3]
    x, y = np.meshgrid((np.arange(u0, u1) - K.ppx) / K.fx, (np.arange(v0, v1) - K.ppy) / K.fy)
    rays = np.ascontiguousarray(np.moveaxis(np.stack([x, y, np.ones_like(x)], axis=-1) @ R.T, -1, 0), np.float32)
    rays.setflags(write=False)  # shared by every call with this window
    return rays


SHADE_AMBIENT = 0.35  # the light a vertical surface still gets: dark, yet its height colour shows
SHADE_WINDOW_PX = 5  # depth is smoothed over this window before normals: D435 noise is ~1 px of slope


def surface_shade(frame: DepthFrame, roi: tuple[int, int, int, int], up_camera: np.ndarray) -> np.ndarray:
    """(v1 - v0, u1 - u0) float32 in [SHADE_AMBIENT, 1]: how much a light along ``up_camera`` (unit,
    camera frame) lights each pixel's surface, from the normals of the smoothed depth image; 1 where
    the depth has no valid neighbours to tell.

    The normal of the surface ``P(u, v) = z(u, v) * ((u - ppx) / fx, (v - ppy) / fy, 1)`` is
    ``dP/du x dP/dv = (-b z_u, -a z_v, a b + b x z_u + a y z_v)`` with ``a = z / fx``, ``b = z / fy``,
    ``x, y`` the pixel's ray slopes and ``z_u, z_v`` the depth's derivatives (Sobel)."""
    u0, v0, u1, v1 = roi
    K = frame.intrinsics
    raw = frame.depth_raw[v0:v1, u0:u1]
    valid = (raw > 0).astype(np.float32)
    z = raw.astype(np.float32) * np.float32(frame.depth_scale_m)
    box = (SHADE_WINDOW_PX, SHADE_WINDOW_PX)
    weight = cv2.blur(valid, box)
    z = np.where(weight > 0.5, cv2.blur(z, box) / np.maximum(weight, 1e-6), 0.0).astype(np.float32)
    z_u, z_v = cv2.Sobel(z, cv2.CV_32F, 1, 0, ksize=3) / 8, cv2.Sobel(z, cv2.CV_32F, 0, 1, ksize=3) / 8
    x = ((np.arange(u0, u1, dtype=np.float32) - K.ppx) / K.fx)[None, :]
    y = ((np.arange(v0, v1, dtype=np.float32) - K.ppy) / K.fy)[:, None]
    a, b = z / np.float32(K.fx), z / np.float32(K.fy)
    n = (-b * z_u, -a * z_v, a * b + b * x * z_u + a * y * z_v)
    norm = np.sqrt(n[0] ** 2 + n[1] ** 2 + n[2] ** 2)
    up = up_camera.astype(np.float32)
    lit = np.abs(n[0] * up[0] + n[1] * up[1] + n[2] * up[2]) / np.maximum(norm, 1e-12)
    shade = SHADE_AMBIENT + (1.0 - SHADE_AMBIENT) * lit
    return np.where((z > 0) & (norm > 0), shade, 1.0).astype(np.float32)


def picker_cloud(frame: DepthFrame, config: StationConfig, max_points: int | None = None):
    """(N, 3) scene points of what the picker camera sees up to the picker, and colors by depth band."""
    z_picker = config.picker.z_picker_m
    pts = _thin(depth_to_points(frame, max_depth_m=z_picker + 0.3), max_points or MAX_POINTS)
    world = transform_points(T_world_picker(config), pts).astype(np.float32)
    return world, colors_by_height(pts[:, 2], z_picker - config.picker.d_obj_m, z_picker)


def rectangle_corners_camera(m: ObjectMeasurement) -> np.ndarray:
    """(4, 3) corners of the fitted footprint at the object's bottom face, picker camera frame."""
    c, s = math.cos(m.phi_rad), math.sin(m.phi_rad)
    eu, ev = np.array([c, s]), np.array([-s, c])
    centre = np.array([m.center_x_m, m.center_y_m])
    corners = [centre + a * m.w_m / 2 * eu + b * m.h_m / 2 * ev for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return np.array([[x, y, m.z_bottom_m] for x, y in corners])


def closed_polyline_segments(corners: np.ndarray) -> np.ndarray:
    """(N, 2, 3) segments joining N corners in a loop."""
    return np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)


def container_outline_segments(config: StationConfig) -> np.ndarray:
    """(12, 2, 3) edges of the container's inside."""
    return box_outline_segments(config.container.inner_size_m)


def box_outline_segments(size_m) -> np.ndarray:
    """(12, 2, 3) edges of a box ``L x W x H`` with a corner at the origin."""
    L, W, H = size_m
    floor = np.array([[0, 0, 0], [L, 0, 0], [L, W, 0], [0, W, 0]], float)
    top = floor + [0, 0, H]
    verticals = np.stack([floor, top], axis=1)
    return np.concatenate([closed_polyline_segments(floor), closed_polyline_segments(top), verticals])


def heightmap_surface(hm: HeightMap, cell_m: float = 0.01):
    """Vertices (V, 3), faces (F, 3) and vertex colors (V, 3) of the height map as flat cells.

    One level square per ``cell_m`` cell at its height (the cell's highest), none joined to its
    neighbours: a joined surface drew a slope from a tall item's top down to the floor, which read
    as a ramp of free floor; between steps one sees the cloud."""
    step = max(1, round(cell_m / hm.resolution_m))
    rows, cols = hm.shape[0] // step, hm.shape[1] // step
    h = hm.heights_m[:rows * step, :cols * step].reshape(rows, step, cols, step).max(axis=(1, 3))
    r = hm.resolution_m * step
    i, j = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    x0, y0, z = (j.ravel() * r), (i.ravel() * r), h.ravel() + 0.002
    corners = [(x0, y0), (x0 + r, y0), (x0 + r, y0 + r), (x0, y0 + r)]
    vertices = np.stack([np.stack([x, y, z], axis=1) for x, y in corners], axis=1).reshape(-1, 3).astype(np.float32)
    k = np.arange(rows * cols)[:, None] * 4
    faces = np.concatenate([k + [0, 1, 2], k + [0, 2, 3]]).astype(np.int32)
    return vertices, faces, colors_by_height(vertices[:, 2], 0.0, hm.H_max_m)


SIDE_BAND_PX = 28  # the strips above and below the height-map image that name the crate's sides
SIDE_BAND_RGB = (70, 70, 70)
FRONT_TEXT, BACK_TEXT = "front (operator)", "back"


def side_label_band(text: str, width: int) -> np.ndarray:
    """(SIDE_BAND_PX, width, 3) uint8 strip with ``text`` centred in white (OpenCV's Hershey font)."""
    band = np.empty((SIDE_BAND_PX, width, 3), np.uint8)
    band[:] = SIDE_BAND_RGB
    font, font_scale, thickness = cv2.FONT_HERSHEY_SIMPLEX, 0.7, 2  # legible at the panel's width
    (w, h), _ = cv2.getTextSize(text, font, font_scale, thickness)
    cv2.putText(band, text, ((width - w) // 2, (SIDE_BAND_PX + h) // 2), font, font_scale, (255, 255, 255),
                thickness, cv2.LINE_AA)
    return band


def heightmap_image(hm: HeightMap, placement=None, scale: int = 2, observed=None) -> np.ndarray:
    """(H, W, 3) uint8 image of the height map seen from above (x right, y up), proposal drawn.

    As the operator sees the crate (the dashboard's default view looks from over the front wall):
    the front wall (y = 0, the operator's side; docs/conventions.md) is the bottom edge, marked by a
    "front (operator)" strip below the map, and the back wall (y = W) by a "back" strip above it.
    The container's origin (the front-left floor corner, where x and y are measured from) is marked
    with its x and y axes. The proposal is filled magenta with a white-and-black outline (legible on
    every height's colour) and a thick white edge on the item's front side (``front_edge``);
    ``observed``: a footprint seen in the container (``Footprint``), outlined in yellow beside it.
    """
    rgb = colors_by_height(hm.heights_m.ravel(), 0.0, hm.H_max_m).reshape(*hm.shape, 3)
    img = cv2.resize(np.ascontiguousarray(rgb[::-1]), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    rows = hm.shape[0]

    def pixels(xy_m) -> np.ndarray:
        return np.round([(x / hm.resolution_m * scale, (rows - y / hm.resolution_m) * scale) for x, y in xy_m]
                        ).astype(np.int32)

    if placement:
        from smartpack.session import placement_box_corners

        footprint = pixels(placement_box_corners(placement))
        fill = img.copy()
        cv2.fillPoly(fill, [footprint], PROPOSAL_FILL_RGB)
        img = cv2.addWeighted(fill, 0.55, img, 0.45, 0.0)
        cv2.polylines(img, [footprint], True, (255, 255, 255), 5, cv2.LINE_AA)
        cv2.polylines(img, [footprint], True, (0, 0, 0), 2, cv2.LINE_AA)
        a, b = pixels(front_edge(placement))
        cv2.line(img, tuple(a), tuple(b), (0, 0, 0), 7, cv2.LINE_AA)
        cv2.line(img, tuple(a), tuple(b), (255, 255, 255), 3, cv2.LINE_AA)
    if observed is not None:
        ring = pixels(observed.corners_xy())
        cv2.polylines(img, [ring], True, (0, 0, 0), 5, cv2.LINE_AA)
        cv2.polylines(img, [ring], True, OBSERVED_RGB, 2, cv2.LINE_AA)
    _draw_origin(img)
    width = img.shape[1]
    return np.concatenate([side_label_band(BACK_TEXT, width), img, side_label_band(FRONT_TEXT, width)])


PROPOSAL_FILL_RGB = (255, 0, 255)
OBSERVED_RGB = (255, 220, 0)  # the observed footprint: yellow, unlike the magenta proposal


def _draw_origin(img: np.ndarray, length_px: int = 44) -> None:
    """The container frame's origin at the image's bottom-left corner, its x axis right, y up."""
    h = img.shape[0]
    o = (6, h - 6)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for colour, width in (((0, 0, 0), 5), ((255, 255, 255), 2)):  # a dark halo, then white: legible on any colour
        cv2.arrowedLine(img, o, (o[0] + length_px, o[1]), colour, width, cv2.LINE_AA, tipLength=0.3)
        cv2.arrowedLine(img, o, (o[0], o[1] - length_px), colour, width, cv2.LINE_AA, tipLength=0.3)
        cv2.putText(img, "x", (o[0] + length_px + 4, o[1] - 2), font, 0.6, colour, width, cv2.LINE_AA)
        cv2.putText(img, "y", (o[0] + 6, o[1] - length_px - 2), font, 0.6, colour, width, cv2.LINE_AA)


def front_edge(p) -> np.ndarray:
    """(2, 2) the ends (x, y) of the footprint's front side, container frame, metres: the ``w`` side
    on the item's own -y, which faces the operator (the front wall) at yaw 0."""
    from smartpack.session import placement_box_corners

    corners = placement_box_corners(p)
    return np.array([corners[0], corners[1]])


@dataclass(frozen=True)
class Footprint:
    """A rectangle on the container floor (an observed placement): centre, sides, yaw, top height.

    Container frame, metres and radians; ``w_m`` along the yaw direction."""

    x_m: float
    y_m: float
    w_m: float
    h_m: float
    yaw_rad: float
    top_m: float

    def corners_xy(self) -> np.ndarray:
        """(4, 2) corners (x, y), counter-clockwise from the item's own (-w/2, -h/2)."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [self.w_m / 2, self.h_m / 2]
        return local @ np.array([[c, s], [-s, c]]) + [self.x_m, self.y_m]


def footprint_segments(fp: Footprint) -> np.ndarray:
    """(4, 2, 3) segments of ``fp``'s outline at its top height, for the 3D scene."""
    corners = np.c_[fp.corners_xy(), np.full(4, fp.top_m + 0.002)]
    return closed_polyline_segments(corners)


# --- the staging shelf ---------------------------------------------------------------------------

SHELF_GAP_M = 0.1  # between the crate's back wall and the shelf, and between its slots
SHELF_SLOT_RGB = (60, 60, 60)
SHELF_ITEM_RGB = (150, 160, 175)  # as an item placed in the crate
SHELF_TARGET_RGB = PROPOSAL_FILL_RGB  # the slot the instruction names, in the proposal's magenta: "this one"


@dataclass(frozen=True)
class ShelfNode:
    """One scene node of the staging shelf, as plain data: compared to the one drawn, it is sent only when
    it changed. Container frame, metres."""

    kind: str
    """"slot" (a flat outline of ``size_m``'s two sides), "item" (a box of ``size_m``) or "label" (``text``)."""
    position: tuple[float, float, float]
    """The slot's centre on the floor; an item's centre; a label's anchor."""
    rgb: tuple[int, int, int] = SHELF_SLOT_RGB
    size_m: tuple[float, ...] = ()
    yaw_rad: float = 0.0
    text: str = ""
    opacity: float = 1.0


def shelf_slot_centres(config: StationConfig) -> list[tuple[float, float]]:
    """(x, y) floor centre of each ``[shelf]`` slot, container frame, metres: behind the crate's back wall
    (y = W; the operator stands at the front, the picker camera at the +x end), where the default view
    (``default_camera_pose``) sees them. ``slot_m`` = (side along x, side along y); slot 1 at the
    left, then along +x, as many to a row as span the crate with a picker station's width on either side
    (at least one; three of the default 0.4 m slots beside the default crate), each row centred on the
    crate, the next row behind."""
    a, b = config.shelf.slot_m
    L, W, _ = config.container.inner_size_m
    per_row = max(1, int((L + 2 * PICKER_OFFSET_M + SHELF_GAP_M) // (a + SHELF_GAP_M)))
    centres = []
    for k in range(config.shelf.slots):
        row, col = divmod(k, per_row)
        in_row = min(per_row, config.shelf.slots - row * per_row)
        x0 = L / 2 - (in_row * a + (in_row - 1) * SHELF_GAP_M) / 2  # the row's left edge
        centres.append((x0 + a / 2 + col * (a + SHELF_GAP_M), W + SHELF_GAP_M + b / 2 + row * (b + SHELF_GAP_M)))
    return centres


def shelf_nodes(config: StationConfig, shelf, target: int | None = None, held=None) -> dict[str, ShelfNode]:
    """The staging shelf's scene nodes by name: per slot (from 0, shown as N + 1) its outline
    ``/shelf/slot_N`` and label ``/shelf/slot_N_label``, and a box ``/shelf/item_N`` of the item on it.

    ``shelf``: the item (an ``Item``: measured sides, as held) on each slot, or None; ``target``: the slot
    the instruction names (put the held item on it, or take its item), drawn in SHELF_TARGET_RGB;
    ``held``: the held item to be put on ``target``, drawn there as where it goes. Nothing with no slots.
    An item's longer side lies along the slot's longer side (as it fits, ``smartpack.orders.fits_shelf``)."""
    a, b = config.shelf.slot_m
    nodes: dict[str, ShelfNode] = {}
    for k, (x, y) in enumerate(shelf_slot_centres(config)):
        n, rgb = k + 1, SHELF_TARGET_RGB if k == target else SHELF_SLOT_RGB
        item = shelf[k] if k < len(shelf) else None
        nodes[f"/shelf/slot_{n}"] = ShelfNode("slot", (x, y, 0.0), rgb, (a, b))
        what = "" if k != target else " · take it" if item is not None else " · put it here"
        nodes[f"/shelf/slot_{n}_label"] = ShelfNode("label", (x, y + b / 2 + 0.03, 0.0), rgb, text=f"slot {n}{what}")
        box = item if item is not None else held if k == target else None
        if box is not None:
            yaw = 0.0 if (box.w_m >= box.h_m) == (a >= b) else math.pi / 2
            rgb, opacity = (SHELF_TARGET_RGB, 0.8) if k == target else (SHELF_ITEM_RGB, 0.55)
            nodes[f"/shelf/item_{n}"] = ShelfNode("item", (x, y, box.d_m / 2), rgb, (box.w_m, box.h_m, box.d_m), yaw,
                                                  opacity=opacity)
    return nodes


def shelf_slot_segments(size_m) -> np.ndarray:
    """(4, 2, 3) outline of a slot's footprint ``(side along x, side along y)`` around its centre, just above
    the floor."""
    a, b = size_m
    return closed_polyline_segments(np.array([[-a / 2, -b / 2, 0.002], [a / 2, -b / 2, 0.002],
                                              [a / 2, b / 2, 0.002], [-a / 2, b / 2, 0.002]]))


PICKER_CROP_MARGIN = 0.3  # the picker image shows the object with this share of its size around it


def picker_image(frame: DepthFrame, config: StationConfig, m: ObjectMeasurement | None, width: int = 480):
    """(h, w, 3) uint8 image of the picker depth frame in the depth band, with the fitted rectangle.

    Cropped to the object when one was measured (with PICKER_CROP_MARGIN around it, at the frame's
    aspect), so it fills the panel; the whole view otherwise."""
    K = frame.intrinsics
    u0, v0, u1, v1 = 0, 0, K.width, K.height
    if m and math.isfinite(m.z_bottom_m):
        uv = project(K, rectangle_corners_camera(m))
        (cu, cv), (su, sv) = uv.mean(axis=0), np.ptp(uv, axis=0) * (1 + 2 * PICKER_CROP_MARGIN)
        aspect = K.width / K.height
        crop_w = min(max(su, sv * aspect, 160.0), K.width)
        crop_h = crop_w / aspect
        u0 = int(np.clip(cu - crop_w / 2, 0, K.width - crop_w))
        v0 = int(np.clip(cv - crop_h / 2, 0, K.height - crop_h))
        u1, v1 = u0 + int(crop_w), v0 + int(crop_h)
    scale = width / (u1 - u0)
    z = cv2.resize(frame.depth_raw[v0:v1, u0:u1], None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    z = z.astype(np.float32) * np.float32(frame.depth_scale_m)
    zp, dobj = config.picker.z_picker_m, config.picker.d_obj_m
    rgb = colors_by_height(z.ravel(), zp - dobj, zp).reshape(*z.shape, 3)
    rgb[(z <= 0) | (z >= zp) | (z <= zp - dobj)] = (30, 30, 30)
    if m and math.isfinite(m.z_bottom_m):
        uv = project(K, rectangle_corners_camera(m))
        cv2.polylines(rgb, [np.round((uv - [u0, v0]) * scale).astype(np.int32)], True, (255, 255, 255), 2)
        cv2.drawMarker(rgb, (round((K.ppx - u0) * scale), round((K.ppy - v0) * scale)), (255, 0, 255),
                       cv2.MARKER_CROSS, 12, 2)
    return rgb


def yaw_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation by ``yaw_rad`` about +z."""
    return (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))
