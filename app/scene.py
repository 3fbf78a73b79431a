"""What the dashboard draws, as plain arrays: clouds colored by height, outlines, the height map.

Pure numpy/OpenCV (no viser), so it is tested without a browser. World frame of the 3D scene =
the container frame (metres, z up); the picker station stands beside the container.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from smartpack.geometry import DepthFrame, Intrinsics, depth_to_points, invert_T, make_T, project, transform_points
from smartpack.heightmap import HeightMap
from smartpack.measure import ObjectMeasurement
from smartpack.station import StationConfig

# Where the upward-looking picker camera stands in the scene: beside the container's +x end.
PICKER_OFFSET_M = 0.45
MAX_POINTS = 150_000  # per camera: keeps viser's float16 stream at 15-30 Hz on loopback
STREAM_POINTS = 40_000  # per camera and live-view update: ~0.4 MB a cloud, 10 a second to a software-WebGL page
STREAM_WIDTH_PX = 640  # live-view frames are decimated to at most this width before they become points


def T_world_picker(config: StationConfig) -> np.ndarray:
    """(4, 4) pose of the picker camera in the scene: looking up (+z), beside the container."""
    L, W, _ = config.container.inner_size_m
    return make_T(np.eye(3), np.array([L + PICKER_OFFSET_M, W / 2, 0.0]))


def default_camera_pose(config: StationConfig) -> tuple[np.ndarray, np.ndarray]:
    """(3,) position and (3,) look-at point of a new client's camera, in the scene (container frame, metres).

    Over the crate's front strip, toward its +x end: a line of sight from a point over the crate's
    footprint to any point inside never crosses a wall, so no wall hides an item however low and
    however close to it (from the operator's side of the front wall, y = 0, an item 30 mm tall within
    about 10 cm of it was hidden). As low as holds the whole crate in view left of the panel, so the
    crate, where the operator places the item, fills most of it; turned 10 degrees toward +x to keep
    the crate clear of the panel. The held item is in the panel's picker image, and in the 3D scene
    beside the crate (zoom out).
    """
    L, W, H = config.container.inner_size_m
    position = np.array([0.78 * L, 0.1 * W, H + 0.8 * max(L, W)])
    ahead_m = 0.6 * W - position[1]
    look_at = np.array([position[0] + ahead_m * math.tan(math.radians(10.0)), 0.6 * W, 0.0])
    return position, look_at


_TURBO_RGB = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_TURBO)[:, 0, ::-1].copy()


def colors_by_height(z_m: np.ndarray, lo_m: float, hi_m: float) -> np.ndarray:
    """(N, 3) uint8 TURBO colors of heights ``z_m`` scaled from ``lo_m`` (blue) to ``hi_m`` (red)."""
    t = np.clip((np.asarray(z_m, np.float32) - lo_m) * np.float32(255 / max(hi_m - lo_m, 1e-6)), 0, 255)
    return _TURBO_RGB[t.astype(np.uint8)]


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
    """(N, 3) points in the container frame around the container, and (N, 3) colors by height."""
    L, W, H = config.container.inner_size_m
    pts = transform_points(config.container_camera.T, depth_to_points(frame, roi=container_roi(frame, config)))
    keep = (pts[:, 0] > -0.05) & (pts[:, 0] < L + 0.05) & (pts[:, 1] > -0.05) & (pts[:, 1] < W + 0.05)
    keep &= (pts[:, 2] > -0.03) & (pts[:, 2] < H + 0.15)
    pts = _thin(pts[keep], max_points or MAX_POINTS).astype(np.float32)
    return pts, colors_by_height(pts[:, 2], 0.0, H)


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
    """Vertices (V, 3), faces (F, 3) and vertex colors (V, 3) of the height map as a surface."""
    step = max(1, round(cell_m / hm.resolution_m))
    h = hm.heights_m[::step, ::step]
    rows, cols = h.shape
    r = hm.resolution_m * step
    ys, xs = (np.arange(rows) + 0.5) * r, (np.arange(cols) + 0.5) * r
    X, Y = np.meshgrid(xs, ys)
    vertices = np.stack([X.ravel(), Y.ravel(), h.ravel() + 0.002], axis=1).astype(np.float32)
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)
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


def heightmap_image(hm: HeightMap, placement=None, scale: int = 2) -> np.ndarray:
    """(H, W, 3) uint8 image of the height map seen from above (x right, y up), proposal outlined.

    As the operator sees the crate (the dashboard's default view looks from over the front wall):
    the front wall (y = 0, the operator's side; docs/conventions.md) is the bottom edge, marked by a
    "front (operator)" strip below the map, and the back wall (y = W) by a "back" strip above it.
    """
    rgb = colors_by_height(hm.heights_m.ravel(), 0.0, hm.H_max_m).reshape(*hm.shape, 3)
    img = cv2.resize(np.ascontiguousarray(rgb[::-1]), None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    if placement:
        rows = hm.shape[0]
        from smartpack.session import placement_box_corners

        px = [(x / hm.resolution_m * scale, (rows - y / hm.resolution_m) * scale) for x, y in
              placement_box_corners(placement)]
        cv2.polylines(img, [np.round(px).astype(np.int32)], True, (255, 0, 255), 2)
    width = img.shape[1]
    return np.concatenate([side_label_band(BACK_TEXT, width), img, side_label_band(FRONT_TEXT, width)])


def picker_image(frame: DepthFrame, config: StationConfig, m: ObjectMeasurement | None, width: int = 480):
    """(h, w, 3) uint8 image of the picker depth frame in the depth band, with the fitted rectangle."""
    K = frame.intrinsics
    scale = width / K.width
    # Colour a downsized frame: the panel image is a quarter of the sensor's width.
    z = cv2.resize(frame.depth_raw, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    z = z.astype(np.float32) * np.float32(frame.depth_scale_m)
    zp, dobj = config.picker.z_picker_m, config.picker.d_obj_m
    rgb = colors_by_height(z.ravel(), zp - dobj, zp).reshape(*z.shape, 3)
    rgb[(z <= 0) | (z >= zp) | (z <= zp - dobj)] = (30, 30, 30)
    if m and math.isfinite(m.z_bottom_m):
        corners = rectangle_corners_camera(m)
        uv = project(K, corners)
        cv2.polylines(rgb, [np.round(uv * scale).astype(np.int32)], True, (255, 255, 255), 2)
        cv2.drawMarker(rgb, (round(K.ppx * scale), round(K.ppy * scale)), (255, 0, 255), cv2.MARKER_CROSS, 12, 2)
    return rgb


def yaw_quaternion(yaw_rad: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation by ``yaw_rad`` about +z."""
    return (math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2))
