"""Station calibration from captures: the container camera's pose and the picker's geometry.

Container camera (``calibrate_container``): from depth frames of the *empty* container, find the
floor plane (RANSAC, then least squares on its inliers), the rim's height above the floor, and the
four inner walls: a wall whose inner face the camera sees is fitted as a plane (RANSAC + least
squares); a wall whose inner face is hidden (the camera stands outside the container's footprint,
beyond that wall) is found from the inner edge of its rim. The walls' lines on the floor give the
inner rectangle, and from it the container frame (docs/conventions.md): origin at an inner floor
corner, x along the long side, z up. Of the two corners that give such a right-handed frame (they
differ by a half turn about z), the one nearest the configured frame's origin is taken, so that a
nearly right configuration keeps its orientation.

Picker (``calibrate_picker``): from frames of a reference box of known size held by the picker,
``Z_picker`` follows from the measured depth of the box's bottom face and its known height, and
the edge bias from the measured footprint against the known one.

Both return a value that is falsy with a reason when the capture does not fit (docs/calibration.md).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field

import cv2
import numpy as np

from smartpack.geometry import DepthFrame, Intrinsics, invert_T, make_T
from smartpack.measure import NO_OBJECT, ObjectMeasurement, measure_object
from smartpack.station import EDGE_BIAS_RANGE_PX, StationConfig


@dataclass(frozen=True)
class ContainerLimits:
    """Tunables and acceptance limits of the container calibration; defaults say where they come from."""

    ransac_iterations: int = 200  # a plane holding 40 % of the points is found with p > 1 - 2e-6
    ransac_points: int = 20_000  # subsample for RANSAC; the least-squares refinement uses every inlier
    inlier_sigma: float = 3.0  # inlier band in D435 depth-noise sigmas (datasheet RMS formula)
    max_floor_tilt_deg: float = 50.0  # the floor faces the camera: at most this far from the line of sight
    min_floor_share: float = 0.3  # floor area seen / configured L x W; less: full, missing or out of view
    min_rim_points: int = 300  # rim points (at full resolution) needed to call the walls found
    wall_band_m: float = 0.15  # how far beyond the visible floor's edge a wall may stand (hidden floor)
    min_face_points: int = 1500  # inliers needed to fit a wall's inner face as a plane
    max_wall_tilt_deg: float = 6.0  # inner face vs the floor's normal (plastic crates have 1-3 deg draft)
    max_corner_error_deg: float = 1.5  # corners of the inner rectangle: 90 deg within this
    size_tolerance_m: float = 0.030  # measured inner size vs configured; beyond: wrong container
    max_fit_rms_ratio: float = 2.5  # floor/wall RMS over the sensor's expected RMS; beyond: not a plane
    fit_rms_floor_m: float = 0.0015  # ... plus this much for surface roughness and the z16 quantum
    rim_edge_bias_px: float = 0.5  # D435 edge fattening, mean 0.5 px (as picker.edge_bias_px)
    empty_margin_m: float = 0.020  # "inside the walls": this far from every wall
    max_stray_share: float = 0.01  # points off the floor inside the walls / floor points; beyond: not empty
    edge_jump_m: float = 0.015  # a depth step this large is an edge the stereo match fattens
    min_face_grazing_deg: float = 8.0  # rays grazing a face closer than this: depth steps of > 15 mm per pixel
    max_step_share: float = 0.6  # face points whose depth changes by more than this share of edge_jump_m per pixel


@dataclass(frozen=True)
class WallFit:
    """One inner wall, in the fitted container frame."""

    side: str
    """"x=0", "x=L", "y=0" or "y=W"."""
    source: str
    """"face": the inner face fitted as a plane; "rim": the inner edge of the rim (face hidden)."""
    points: int
    rms_m: float
    """RMS distance of the inliers from the fitted plane (face) or line (rim edge), metres."""
    tilt_rad: float = 0.0
    """Angle between the inner face and the floor's normal (0 for a rim edge: assumed vertical)."""


@dataclass(frozen=True)
class ContainerCalibration:
    """The container frame found in a capture, or a reason (falsy)."""

    ok: bool
    reason: str = ""
    T_container_camera: np.ndarray = field(default_factory=lambda: np.full((4, 4), np.nan))
    """(4, 4) camera frame -> container frame, metres."""
    inner_size_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    """Measured inner L x W (at the floor) x H (rim above the floor), metres."""
    floor_points: int = 0
    floor_rms_m: float = math.nan
    """RMS distance of the floor's inliers from the fitted plane (flatness), metres."""
    expected_rms_m: float = math.nan
    """The D435's RMS depth noise at the floor's depth (datasheet formula), for comparison."""
    rim_rms_m: float = math.nan
    walls: tuple[WallFit, ...] = ()
    corner_error_rad: float = math.nan
    """Largest deviation of the inner rectangle's corners from 90 deg."""
    floor_seen_share: float = math.nan
    """Floor area seen / configured L x W."""
    stray_points: int = 0
    """Points inside the walls that are neither floor nor wall (items, or noise)."""
    corner_note: str = ""
    """Which of the two valid corners became the origin, and why."""

    def __bool__(self) -> bool:
        return self.ok

    @classmethod
    def failure(cls, reason: str, **kwargs) -> ContainerCalibration:
        return cls(ok=False, reason=reason, **kwargs)

    def apply(self, config: StationConfig) -> StationConfig:
        """``config`` with this T_container_camera and inner size (ValueError on a failed calibration)."""
        if not self.ok:
            raise ValueError(f"container calibration: nothing to apply ({self.reason})")
        T = tuple(tuple(round(float(v), 9) for v in row) for row in self.T_container_camera)
        cam = dataclasses.replace(config.container_camera, T_container_camera=T)
        size = tuple(round(float(v), 6) for v in self.inner_size_m)
        return dataclasses.replace(config, container_camera=cam, container=dataclasses.replace(config.container,
                                                                                              inner_size_m=size))


def _depth_sigma_m(z_m: np.ndarray, fx: float, camera) -> np.ndarray:
    """D435 RMS depth error at depth ``z_m``: z^2 * subpixel / (f * B) (datasheet)."""
    return z_m * z_m * camera.subpixel_rms_px / (fx * camera.baseline_m)


def median_depth(frames: list[DepthFrame]) -> tuple[np.ndarray, DepthFrame]:
    """(H, W) float64 per-pixel median depth in metres over ``frames`` (0 where most frames have none)."""
    if not frames:
        raise ValueError("calibration: expected at least one depth frame, got none")
    f0 = frames[0]
    for f in frames[1:]:
        if f.intrinsics != f0.intrinsics:
            raise ValueError("calibration: expected frames of one camera, got frames with different intrinsics")
    if len(frames) == 1:
        return f0.depth_m.astype(np.float64), f0
    stack = np.stack([f.depth_m for f in frames]).astype(np.float64)
    stack[stack <= 0] = np.nan
    enough = np.sum(np.isfinite(stack), axis=0) * 2 > len(frames)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels: masked just below
        z = np.nanmedian(stack, axis=0)
    return np.where(enough & np.isfinite(z), z, 0.0), f0


def _steady(z: np.ndarray, sigma: np.ndarray, scale_m: float) -> np.ndarray:
    """(H, W) bool: valid pixels near the median of their 3x3 neighbourhood (no flying or hot pixels)."""
    raw = np.clip(np.round(z / scale_m), 0, 65535).astype(np.uint16)
    med = cv2.medianBlur(raw, 3).astype(np.float64) * scale_m
    return (z > 0) & (np.abs(z - med) < np.maximum(4.0 * sigma, 2.0 * scale_m))


def _plane_from_disparity(coef: np.ndarray, K) -> tuple[np.ndarray, float]:
    """The camera-frame plane (unit n, d with n.p + d = 0) of 1/z = a u + b v + c."""
    a, b, c = coef
    n_plane = np.array([a * K.fx, b * K.fy, a * K.ppx + b * K.ppy + c])  # n_plane . p = 1
    s = float(np.linalg.norm(n_plane))
    return n_plane / s, -1.0 / s


def _refine_plane(uv: np.ndarray, z: np.ndarray, K, n: np.ndarray, d: float, tol_inv_m: float, iterations: int = 3):
    """Least squares of the plane on its inliers, in inverse depth; (n, d, inlier mask).

    A plane seen through a pinhole has 1/z linear in the pixel (u, v), and the D435's noise is
    Gaussian with a constant RMS in disparity (proportional to 1/z): so ordinary least squares of
    1/z on (u, v) is the unbiased fit, where a 3-D fit would be tilted by the noise along the rays.
    ``tol_inv_m`` is the inlier band in 1/z (1/m).
    """
    A = np.column_stack([uv, np.ones(len(z))])
    inv_z = 1.0 / z

    def predicted(n_, d_):  # 1/z of the plane n.p + d = 0 through each pixel
        r = np.column_stack([(uv[:, 0] - K.ppx) / K.fx, (uv[:, 1] - K.ppy) / K.fy, np.ones(len(z))])
        return -(r @ n_) / d_

    inl = np.abs(inv_z - predicted(n, d)) < tol_inv_m
    for _ in range(iterations):
        if inl.sum() < 3:
            break
        coef, *_ = np.linalg.lstsq(A[inl], inv_z[inl], rcond=None)
        n2, d2 = _plane_from_disparity(coef, K)
        if n2 @ n < 0:
            n2, d2 = -n2, -d2
        n, d = n2, d2
        inl = np.abs(inv_z - A @ coef) < tol_inv_m
    return n, d, inl


def _ransac_plane(P: np.ndarray, threshold_m: float, iterations: int, seed: int):
    import open3d as o3d

    o3d.utility.random.seed(seed)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P))
    model, idx = pcd.segment_plane(threshold_m, 3, iterations)
    model = np.asarray(model, dtype=np.float64)
    norm = np.linalg.norm(model[:3])
    return model[:3] / norm, float(model[3] / norm), np.asarray(idx, dtype=np.int64)


def _components(mask: np.ndarray, priors: list[tuple[float, float]], min_px: int = 2000):
    """The connected regions of ``mask`` (closed by 3x3) of at least ``min_px`` pixels, each with a tier:
    the index of the first prior pixel (u, v) the region holds, or ``len(priors)`` for none."""
    closed = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) & mask
    n, labels, stats, _ = cv2.connectedComponentsWithStats(closed.astype(np.uint8), connectivity=8)
    out = []
    for label in range(1, n):
        if stats[label, cv2.CC_STAT_AREA] < min_px:
            continue
        tier = len(priors)
        for i, (pu, pv) in enumerate(priors):
            u0, v0 = int(round(pu)), int(round(pv))
            if 0 <= u0 < mask.shape[1] and 0 <= v0 < mask.shape[0]:
                window = labels[max(v0 - 4, 0): v0 + 5, max(u0 - 4, 0): u0 + 5]
                if np.count_nonzero(window == label) * 2 > window.size:
                    tier = i
                    break
        out.append((labels == label, tier))
    return out


def _line_intersection(l1: tuple[np.ndarray, float], l2: tuple[np.ndarray, float]) -> np.ndarray:
    """Point where lines nu1.p = c1 and nu2.p = c2 meet (2-D)."""
    A = np.array([l1[0], l2[0]])
    return np.linalg.solve(A, np.array([l1[1], l2[1]]))


@dataclass(frozen=True)
class _Capture:
    """The container as the camera saw it: the per-pixel median depth and its steady pixels as points."""

    z_m: np.ndarray
    """(H, W) median depth, metres (0: none)."""
    K: Intrinsics
    rays: np.ndarray
    """(H, W, 3) each pixel's ray (z = 1), camera frame."""
    valid: np.ndarray
    """(H, W) bool: the steady pixels, the only ones used."""
    vv: np.ndarray
    uu: np.ndarray
    """(N,) row and column of each steady pixel."""
    points: np.ndarray
    """(N, 3) their points, camera frame, metres."""
    sigma_m: np.ndarray
    """(N,) the D435's RMS depth noise at each point, metres."""
    tol_inv_m: float
    """Inlier band of a plane fit in inverse depth, 1/m (the noise is constant in disparity)."""


def _capture(frames: list[DepthFrame], camera, lim: ContainerLimits) -> _Capture:
    z, f0 = median_depth(frames)
    K = f0.intrinsics
    sigma = _depth_sigma_m(z, K.fx, camera)
    valid = _steady(z, sigma, f0.depth_scale_m)
    rays = K.rays()
    vv, uu = np.nonzero(valid)
    tol_inv = lim.inlier_sigma * camera.subpixel_rms_px / (K.fx * camera.baseline_m)
    return _Capture(z, K, rays, valid, vv, uu, rays[vv, uu] * z[vv, uu][:, None], sigma[vv, uu], tol_inv)


@dataclass(frozen=True)
class _Floor:
    """The container's floor, and the floor coordinates the rim and walls are found in."""

    n: np.ndarray
    """(3,) unit normal toward the camera, camera frame."""
    d: float
    """The plane is n.p + d = 0: d is the camera's height above the floor, metres."""
    idx: np.ndarray
    """(M,) the floor's points among the capture's."""
    rms_m: float
    """RMS distance of the floor's points from the plane, metres."""
    expected_rms_m: float
    """The sensor's RMS depth noise over them, metres."""
    seen_share: float
    """Floor area seen / configured L x W."""
    e1: np.ndarray
    e2: np.ndarray
    """(3,) floor axes, camera frame: e1 along the configured container x, e2 = n x e1."""
    height_m: np.ndarray
    """(N,) each point's height above the floor, metres."""
    uv_m: np.ndarray
    """(N, 2) each point's coordinates along e1, e2, metres."""

    def report(self) -> dict:
        return dict(floor_points=int(self.idx.size), floor_rms_m=self.rms_m, expected_rms_m=self.expected_rms_m,
                    floor_seen_share=self.seen_share)


def _floor_priors(K, T_cam_nom: np.ndarray, size_m) -> list[tuple[float, float]]:
    """Pixels (u, v) where the floor is expected, best first: the configured floor centre, the image centre."""
    L_nom, W_nom, _ = size_m
    prior_c = T_cam_nom[:3, :3] @ np.array([L_nom / 2, W_nom / 2, 0.0]) + T_cam_nom[:3, 3]
    priors = [(K.width / 2, K.height / 2)]
    if prior_c[2] > 0:
        priors.insert(0, (prior_c[0] / prior_c[2] * K.fx + K.ppx, prior_c[1] / prior_c[2] * K.fy + K.ppy))
    return priors


def _floor_region(cap: _Capture, priors, lim: ContainerLimits, rng: np.random.Generator):
    """The floor's first guess: (n, d, (H, W) region) of a connected plane facing the camera, or None.

    Planes are taken out of the points by RANSAC one after the other; of their connected regions,
    the one holding the first prior pixel wins, else the largest. A larger plane around the
    container (the ground, a table) is then not taken for its floor.
    """
    P, z = cap.points, cap.z_m
    thr = max(lim.inlier_sigma * float(np.median(cap.sigma_m)), 0.004)
    remaining = np.arange(P.shape[0])
    best = None
    for _ in range(4):
        if remaining.size < 1000:
            break
        sub = remaining[rng.choice(remaining.size, min(lim.ransac_points, remaining.size), replace=False)]
        n, d, idx = _ransac_plane(P[sub], thr, lim.ransac_iterations, int(rng.integers(1 << 30)))
        if d < 0:  # orient the normal toward the camera (the origin): n.0 + d > 0
            n, d = -n, -d
        on_plane = np.abs(P[remaining] @ n + d) < thr
        members = remaining[on_plane]
        remaining = remaining[~on_plane]
        if members.size < 100:
            continue
        c = P[members].mean(axis=0)
        facing = float(n @ (-c) / np.linalg.norm(c))
        if facing < math.cos(math.radians(lim.max_floor_tilt_deg)):
            continue
        mask = np.zeros(z.shape, bool)
        mask[cap.vv[members], cap.uu[members]] = True
        for comp, tier in _components(mask, priors):
            count = int(comp.sum())
            if best is None or (tier, -count) < (best[4], -best[3]):
                best = (n, d, comp, count, tier)
    return None if best is None else best[:3]


def _find_floor(cap: _Capture, config: StationConfig, lim: ContainerLimits, rng: np.random.Generator) -> _Floor | None:
    """The floor plane fitted on the region ``_floor_region`` found (None: no plane faces the camera)."""
    T_cam_nom = invert_T(config.container_camera.T)
    L_nom, W_nom, _ = (float(v) for v in config.container.inner_size_m)
    region = _floor_region(cap, _floor_priors(cap.K, T_cam_nom, (L_nom, W_nom, 0.0)), lim, rng)
    if region is None:
        return None
    n, d, comp = region
    P, sig, z, K = cap.points, cap.sigma_m, cap.z_m, cap.K
    in_comp = comp[cap.vv, cap.uu]
    uv_px = np.column_stack([cap.uu, cap.vv]).astype(np.float64)
    n, d, inl = _refine_plane(uv_px[in_comp], z[cap.vv, cap.uu][in_comp], K, n, d, cap.tol_inv_m)
    if d < 0:
        n, d = -n, -d
    floor_idx = np.flatnonzero(in_comp)[inl]
    res = P[floor_idx] @ n + d
    ray_unit = P[floor_idx] / np.linalg.norm(P[floor_idx], axis=1, keepdims=True)
    z_floor = z[cap.vv, cap.uu][floor_idx]
    area_px = (z_floor / K.fx) * (z_floor / K.fy)  # each pixel's footprint facing the camera, m^2
    floor_area = float(np.sum(area_px / np.maximum(np.abs(ray_unit @ n), 0.2)))
    # Floor coordinates: e1 along the configured container x, e2 = n x e1, heights along n.
    e1 = T_cam_nom[:3, 0] - n * (T_cam_nom[:3, 0] @ n)
    if np.linalg.norm(e1) < 0.3:
        e1 = np.array([1.0, 0, 0]) - n * n[0]
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    return _Floor(
        n, d, floor_idx, rms_m=float(np.sqrt(np.mean(res**2))),
        expected_rms_m=float(np.sqrt(np.mean(sig[floor_idx] ** 2))), seen_share=floor_area / (L_nom * W_nom),
        e1=e1, e2=e2, height_m=P @ n + d, uv_m=np.stack([P @ e1, P @ e2], axis=1),
    )


def _floor_refusal(floor: _Floor, lim: ContainerLimits) -> str:
    """Why this floor is not an empty container's ("" when it is)."""
    if floor.seen_share < lim.min_floor_share:
        return (f"too few floor points: {floor.seen_share:.0%} of the configured floor seen (need "
                f"{lim.min_floor_share:.0%}); is the container empty, in view, and the right one?")
    if floor.rms_m > lim.max_fit_rms_ratio * floor.expected_rms_m + lim.fit_rms_floor_m:
        return (f"the floor is not flat: RMS {floor.rms_m * 1000:.1f} mm against {floor.expected_rms_m * 1000:.1f} "
                "mm of sensor noise; is the container empty?")
    return ""


@dataclass(frozen=True)
class _Rim:
    """The rim: the plane at height ``height_m`` above the floor, parallel to it."""

    height_m: float
    """The rim's height above the floor (the inner H), metres."""
    sel: np.ndarray
    """(N,) bool: the capture's points on the rim."""
    tol_m: np.ndarray
    """(N,) how far from the rim's height a point may be and count as on it, metres."""
    rms_m: float
    """RMS of the rim points' heights about ``height_m``, metres (NaN with no rim point)."""


def _find_rim(cap: _Capture, floor: _Floor, H_nom: float, lim: ContainerLimits) -> _Rim | None:
    """The densest height above the floor in the configured H's range; None when nothing is there."""
    h_all = floor.height_m
    cand = (h_all > 0.4 * H_nom) & (h_all < 1.6 * H_nom)
    bins = np.arange(0.4 * H_nom, 1.6 * H_nom + 0.002, 0.002)
    hist, _ = np.histogram(h_all[cand], bins)
    hist3 = np.convolve(hist, np.ones(3), mode="same")
    if hist3.size == 0 or hist3.max() < lim.min_rim_points / 4:
        return None
    tol = np.maximum(lim.inlier_sigma * cap.sigma_m, 0.003)
    H = float(bins[int(np.argmax(hist3))] + 0.001)
    for _ in range(3):
        H = float(np.mean(h_all[np.abs(h_all - H) < tol]))
    rim_sel = np.abs(h_all - H) < tol
    # The rim's height from its inner pixels: at its edges, flying pixels lean toward the floor.
    rim_img = np.zeros(cap.z_m.shape, np.uint8)
    rim_img[cap.vv[rim_sel], cap.uu[rim_sel]] = 1
    core = cv2.erode(rim_img, np.ones((3, 3), np.uint8))[cap.vv, cap.uu] > 0
    if core.sum() >= lim.min_rim_points // 4:
        H = float(np.mean(h_all[core & rim_sel]))
        rim_sel = np.abs(h_all - H) < tol
    rms = float(np.sqrt(np.mean((h_all[rim_sel] - H) ** 2))) if rim_sel.any() else math.nan
    return _Rim(H, rim_sel, tol, rms)


@dataclass(frozen=True)
class _WallLine:
    """One inner wall's foot on the floor: the line nu.p = c in floor coordinates, nu outward."""

    m: np.ndarray
    """(2,) the outward normal of the visible floor's side it was looked for at."""
    nu: np.ndarray
    """(2,) unit outward normal of the line."""
    c: float
    fit: WallFit


def _below_rim_image(cap: _Capture, floor: _Floor, rim: _Rim) -> np.ndarray:
    """(H, W) bool: pixels not on the rim and not as high as it (invalid, or lower)."""
    vv, uu = cap.vv, cap.uu
    h_img = np.full(cap.z_m.shape, np.nan)
    h_img[vv, uu] = floor.height_m
    rim_img = np.zeros(cap.z_m.shape, bool)
    rim_img[vv[rim.sel], uu[rim.sel]] = True
    rim_tol_img = np.zeros(cap.z_m.shape)
    rim_tol_img[vv, uu] = rim.tol_m
    return ~rim_img & ~(h_img >= rim.height_m - rim_tol_img)


def _gently_sloped(cap: _Capture, lim: ContainerLimits) -> np.ndarray:
    """(N,) bool: points whose depth changes by less than ``max_step_share * edge_jump_m`` per pixel.

    Depth that changes faster is a surface seen at a grazing angle: stereo matching smears it
    toward the nearer neighbour (the simulator fattens it as an edge)."""
    zb = cv2.blur(np.where(cap.valid, cap.z_m, 0.0), (5, 5))
    step_px = np.maximum(np.abs(np.gradient(zb, axis=0)), np.abs(np.gradient(zb, axis=1)))
    return step_px[cap.vv, cap.uu] < lim.max_step_share * lim.edge_jump_m


def _find_walls(cap: _Capture, floor: _Floor, rim: _Rim, lim: ContainerLimits) -> list[_WallLine] | None:
    """The four inner walls, for the visible floor's sides +a1, -a1, +a2, -a2 (its minimum-area
    rectangle's axes); None when a side has neither an inner face nor a rim edge to fit.

    Each wall is looked for in a band beyond its side of the visible floor: as its inner face where
    the camera sees it, else as the inner edge of its rim."""
    uv_all, h_all = floor.uv_m, floor.height_m
    fl = uv_all[floor.idx]
    (cx, cy), (sx, sy), ang = cv2.minAreaRect(fl[:: max(1, fl.shape[0] // 20000)].astype(np.float32))
    a1 = np.array([math.cos(math.radians(ang)), math.sin(math.radians(ang))])
    a2 = np.array([-a1[1], a1[0]])
    centre = np.array([cx, cy])
    halves = (sx / 2, sy / 2)
    ring = (h_all > 0.015) & (h_all < rim.height_m + 0.01)
    below_img = _below_rim_image(cap, floor, rim)
    gentle = _gently_sloped(cap, lim)
    lines = []
    for axis, other, half_a, half_o in ((a1, a2, halves[0], halves[1]), (a2, a1, halves[1], halves[0])):
        for sign in (+1.0, -1.0):
            m = sign * axis  # outward normal of this side (2-D)
            s0 = float(centre @ m) + half_a
            off = uv_all @ m - s0
            along = (uv_all - centre) @ other
            side_band = (off > -0.015) & (off < lim.wall_band_m) & (np.abs(along) < 0.8 * half_o)
            line = _wall_from_face(cap, floor, rim, m, ring & side_band & gentle, lim)
            if line is None:
                line = _wall_from_rim(cap, floor, rim, below_img, m, rim.sel & side_band, lim)
            if line is None:
                return None
            lines.append(_WallLine(m, *line))
    return lines


@dataclass(frozen=True)
class _ContainerFrame:
    """The container frame from the four walls' lines (docs/conventions.md)."""

    T_camera_container: np.ndarray
    """(4, 4) container frame -> camera frame, metres."""
    length_m: float
    width_m: float
    """The inner rectangle's sides at the floor: along x (the long one) and y, metres."""
    corner_error_rad: float
    """Largest deviation of the inner rectangle's corners from 90 deg."""
    walls: tuple[WallFit, ...]
    """x=0, x=L, y=0, y=W."""
    corner_note: str


def _name_sides(lines: list[_WallLine]) -> tuple[int, int, int, int, np.ndarray]:
    """Which of ``lines`` (sides +a1, -a1, +a2, -a2) are the walls x=0, x=L, y=0, y=W, and the x
    direction (2-D, along the longer side) that makes x, y, z up a right-handed frame."""
    len_a1 = abs(lines[0].c + lines[1].c)  # outward normals are opposite: offsets add up to the width
    len_a2 = abs(lines[2].c + lines[3].c)
    if len_a1 >= len_a2:  # the container is longer along a1: x runs along a1
        x_sides, y_sides = (0, 1), (2, 3)
    else:
        x_sides, y_sides = (2, 3), (0, 1)
    # x-sides are the walls at x = 0 and x = L; their normals run along x.
    nx = lines[x_sides[0]].nu - lines[x_sides[1]].nu
    ny_dir = lines[y_sides[0]].nu - lines[y_sides[1]].nu
    xh = nx / np.linalg.norm(nx)
    yh = np.array([-xh[1], xh[0]])
    y_first = (y_sides[1], y_sides[0]) if yh @ ny_dir < 0 else y_sides
    # With x = xh, y = yh (right-handed with z up): the x=0 wall's outward normal is -x.
    return x_sides[1], x_sides[0], y_first[1], y_first[0], xh


def _corners(lines: list[_WallLine], x_lo: int, x_hi: int, y_lo: int, y_hi: int) -> dict[tuple[int, int], np.ndarray]:
    """The inner rectangle's corners (2-D floor coordinates), keyed (0, 0) for x=0, y=0 to (1, 1)."""
    def meet(i, j):
        return _line_intersection((lines[i].nu, lines[i].c), (lines[j].nu, lines[j].c))

    return {(0, 0): meet(x_lo, y_lo), (1, 0): meet(x_hi, y_lo), (1, 1): meet(x_hi, y_hi), (0, 1): meet(x_lo, y_hi)}


def _largest_corner_error(corners: dict[tuple[int, int], np.ndarray]) -> float:
    """Largest deviation of the rectangle's corner angles from 90 deg, radians."""
    order = [(0, 0), (1, 0), (1, 1), (0, 1)]
    corner_err = 0.0
    for i, k in enumerate(order):
        a = corners[order[i - 1]] - corners[k]
        b = corners[order[(i + 1) % 4]] - corners[k]
        angle = math.acos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1, 1))
        corner_err = max(corner_err, abs(angle - math.pi / 2))
    return corner_err


def _mean_x_axis(lines: list[_WallLine], xh: np.ndarray, x_walls: tuple[int, int], y_walls: tuple[int, int]):
    """The x axis (2-D unit vector): the mean direction of the four walls (long walls' direction,
    short walls' normal) and ``xh``."""
    dirs = [xh]
    for i in y_walls:
        nu = lines[i].nu
        t = np.array([nu[1], -nu[0]])
        dirs.append(t if t @ xh > 0 else -t)
    for i in x_walls:
        nu = lines[i].nu
        dirs.append(nu if nu @ xh > 0 else -nu)
    x = np.mean(dirs, axis=0)
    return x / np.linalg.norm(x)


def _container_frame(lines: list[_WallLine], floor: _Floor, T_cam_nom: np.ndarray) -> _ContainerFrame:
    """The frame at the floor corner that gives x along the long side, z up, right-handed.

    Two corners do: (0, 0) with (x, y) and (1, 1) with (-x, -y). The one nearest the configured
    origin (``T_cam_nom``: container -> camera) is taken."""
    x_lo, x_hi, y_lo, y_hi, xh = _name_sides(lines)
    corners = _corners(lines, x_lo, x_hi, y_lo, y_hi)
    L = (np.linalg.norm(corners[(1, 0)] - corners[(0, 0)]) + np.linalg.norm(corners[(1, 1)] - corners[(0, 1)])) / 2
    W = (np.linalg.norm(corners[(0, 1)] - corners[(0, 0)]) + np.linalg.norm(corners[(1, 1)] - corners[(1, 0)])) / 2
    xh = _mean_x_axis(lines, xh, (x_lo, x_hi), (y_lo, y_hi))
    side_names = {x_lo: "x=0", x_hi: "x=L", y_lo: "y=0", y_hi: "y=W"}
    walls = tuple(dataclasses.replace(lines[i].fit, side=side_names[i]) for i in (x_lo, x_hi, y_lo, y_hi))
    n, e1, e2 = floor.n, floor.e1, floor.e2
    p0 = -floor.d * n  # the foot of the camera's perpendicular on the floor
    nominal_origin = T_cam_nom[:3, 3]
    candidates = []
    for key, sgn in (((0, 0), 1.0), ((1, 1), -1.0)):
        o2 = corners[key]
        origin = p0 + o2[0] * e1 + o2[1] * e2
        x3 = sgn * (xh[0] * e1 + xh[1] * e2)
        T = make_T(np.column_stack([x3, np.cross(n, x3), n]), origin)
        candidates.append((float(np.linalg.norm(origin - nominal_origin)), T))
    candidates.sort(key=lambda c: c[0])
    (dist, T_cam_cont), (dist_other, _) = candidates
    note = (f"origin at the floor corner {dist * 1000:.0f} mm from the configured origin "
            f"(the other valid corner is {dist_other * 1000:.0f} mm from it)")
    return _ContainerFrame(T_cam_cont, float(L), float(W), _largest_corner_error(corners), walls, note)


def _stray_heights(cap: _Capture, frame: _ContainerFrame, lim: ContainerLimits) -> np.ndarray:
    """(S,) heights above the floor (container frame z, metres) of the points inside the walls
    that are neither floor nor wall: items, or noise."""
    T = frame.T_camera_container
    pc = cap.points @ T[:3, :3] - T[:3, 3] @ T[:3, :3]  # container frame
    inside = (pc[:, 0] > lim.empty_margin_m) & (pc[:, 0] < frame.length_m - lim.empty_margin_m)
    inside &= (pc[:, 1] > lim.empty_margin_m) & (pc[:, 1] < frame.width_m - lim.empty_margin_m)
    band = np.maximum(lim.inlier_sigma * cap.sigma_m, 0.010)
    stray = inside & ((pc[:, 2] > band) | (pc[:, 2] < -band))
    return pc[stray, 2]


def _acceptance_refusal(floor: _Floor, frame: _ContainerFrame, H: float, stray_h: np.ndarray, nominal_m,
                        lim: ContainerLimits) -> str:
    """Why the found container is not the configured one, empty ("" when it is): things inside,
    a size far from the configured, corners off 90 deg, a wall that is no plane or leans."""
    L, W = frame.length_m, frame.width_m
    L_nom, W_nom, H_nom = nominal_m
    if stray_h.size > lim.max_stray_share * floor.idx.size:
        what = "above" if np.sum(stray_h > 0) >= np.sum(stray_h < 0) else "below"
        return (f"the container is not empty: {stray_h.size} points {what} the floor inside the walls "
                f"({stray_h.size / floor.idx.size:.1%} of the floor's; limit {lim.max_stray_share:.0%})")
    for name, got, want in (("L", L, L_nom), ("W", W, W_nom), ("H", H, H_nom)):
        if abs(got - want) > lim.size_tolerance_m:
            return (f"inner size {L * 1000:.0f} x {W * 1000:.0f} x {H * 1000:.0f} mm is far from the configured "
                    f"{L_nom * 1000:.0f} x {W_nom * 1000:.0f} x {H_nom * 1000:.0f} mm ({name} off by "
                    f"{(got - want) * 1000:+.0f} mm, tolerance {lim.size_tolerance_m * 1000:.0f} mm): wrong container, "
                    "or container.inner_size_m needs editing")
    if frame.corner_error_rad > math.radians(lim.max_corner_error_deg):
        return f"the walls do not form a rectangle: a corner is {math.degrees(frame.corner_error_rad):.1f} deg off 90"
    wall_limit = lim.max_fit_rms_ratio * floor.expected_rms_m + lim.fit_rms_floor_m
    for w in frame.walls:
        if w.rms_m > wall_limit:
            return f"wall {w.side} does not fit a plane: RMS {w.rms_m * 1000:.1f} mm (limit {wall_limit * 1000:.1f})"
        if w.tilt_rad > math.radians(lim.max_wall_tilt_deg):
            return (f"wall {w.side} leans {math.degrees(w.tilt_rad):.1f} deg from the floor's normal "
                    f"(limit {lim.max_wall_tilt_deg:.0f})")
    return ""


def calibrate_container(
    frames: list[DepthFrame] | DepthFrame, config: StationConfig, limits: ContainerLimits | None = None,
    rng: np.random.Generator | int | None = 0,
) -> ContainerCalibration:
    """The container frame and inner size from frames of the empty container (module docstring).

    Floor, rim, walls, the frame they give, then acceptance: each piece that finds nothing, or
    finds what an empty configured container would not show, ends in a falsy result with the
    reason and what was measured so far.

    Args:
        frames: one or more depth frames of the container camera (a per-pixel median is used).
        config: the station; uses the container camera's noise model, the configured
            ``T_container_camera`` (to choose the corner) and ``container.inner_size_m`` (as a check).
        limits: acceptance limits (``ContainerLimits`` defaults).
        rng: seeds RANSAC.
    """
    lim = limits or ContainerLimits()
    failure = ContainerCalibration.failure
    nominal = tuple(float(v) for v in config.container.inner_size_m)
    cap = _capture([frames] if isinstance(frames, DepthFrame) else list(frames), config.container_camera, lim)
    if cap.vv.size < 1000:
        return failure(f"the capture has only {cap.vv.size} valid depth pixels")
    floor = _find_floor(cap, config, lim, np.random.default_rng(rng))
    if floor is None:
        return failure("no floor: no plane facing the camera in the capture")
    found = floor.report()
    if reason := _floor_refusal(floor, lim):
        return failure(reason, **found)
    rim = _find_rim(cap, floor, nominal[2], lim)
    if rim is None:
        return failure("walls not found: no rim above the floor in the capture", **found)
    if rim.sel.sum() < lim.min_rim_points:
        return failure(f"walls not found: {int(rim.sel.sum())} rim points (need {lim.min_rim_points})", **found)
    found["rim_rms_m"] = rim.rms_m
    lines = _find_walls(cap, floor, rim, lim)
    if lines is None:
        return failure("walls not found: no inner face or rim edge on one side of the floor", **found)
    frame = _container_frame(lines, floor, invert_T(config.container_camera.T))
    stray_h = _stray_heights(cap, frame, lim)
    found.update(walls=frame.walls, corner_error_rad=frame.corner_error_rad,
                 T_container_camera=invert_T(frame.T_camera_container),
                 inner_size_m=(frame.length_m, frame.width_m, rim.height_m), corner_note=frame.corner_note,
                 stray_points=int(stray_h.size))
    reason = _acceptance_refusal(floor, frame, rim.height_m, stray_h, nominal, lim)
    return ContainerCalibration(ok=not reason, reason=reason, **found)


def _wall_from_face(cap: _Capture, floor: _Floor, rim: _Rim, m: np.ndarray, sel: np.ndarray, lim: ContainerLimits):
    """The wall's foot line on the floor from its inner face, (nu, c, WallFit); or None when too
    little of it is seen well. ``m``: the side's outward normal; ``sel``: (N,) the points to look at.

    The face's points are fitted as ``off = a + b h + c t`` (``off`` the offset along the outward
    normal ``m``, ``t`` along the wall, ``h`` the height): a plane whose residuals are horizontal,
    which stays well conditioned when the face is seen obliquely, and whose foot (h = 0) is
    ``off = a + c t``. ``atan(b)`` is the wall's lean.
    """
    P, h_all, uv_all, H = cap.points, floor.height_m, floor.uv_m, rim.height_m
    face = sel & (h_all > 0.15 * H) & (h_all < 0.85 * H)
    idx = np.flatnonzero(face)
    if idx.size < lim.min_face_points:
        return None
    t_dir = np.array([-m[1], m[0]])
    off, along, h = uv_all[idx] @ m, uv_all[idx] @ t_dir, h_all[idx]
    # Rays that graze the face give depth the stereo match smears (and the simulator fattens).
    rays_unit = P[idx] / np.linalg.norm(P[idx], axis=1, keepdims=True)
    m3_incidence = np.abs(rays_unit @ _lift(m, P, uv_all, idx))
    ok = m3_incidence > math.sin(math.radians(lim.min_face_grazing_deg))
    if ok.sum() < lim.min_face_points:
        return None
    off, along, h = off[ok], along[ok], h[ok]
    keep = np.abs(off - np.median(off)) < 0.02
    for _ in range(4):
        if keep.sum() < lim.min_face_points:
            return None
        A = np.column_stack([np.ones(keep.sum()), h[keep], along[keep]])
        coef, *_ = np.linalg.lstsq(A, off[keep], rcond=None)
        r = off - (coef[0] + coef[1] * h + coef[2] * along)
        mad = float(np.median(np.abs(r[keep]))) * 1.4826 + 1e-4
        keep = np.abs(r) < 3.0 * mad
    if keep.sum() < lim.min_face_points or np.ptp(h[keep]) < 0.4 * H:
        return None
    a, b, c = coef
    if a + b * floor.d <= 0:
        return None  # the camera is beyond this surface: a wall's outer face, seen from outside
    nu = m - c * t_dir
    s = float(np.linalg.norm(nu))
    rms = float(np.sqrt(np.mean(r[keep] ** 2)))
    return nu / s, a / s, WallFit("", "face", int(keep.sum()), rms, abs(math.atan(b)))


def _lift(m, P, uv_all, idx):
    """The 2-D direction ``m`` (floor coordinates) as a camera-frame vector."""
    # uv_all = P @ [e1 e2]: recover e1, e2 by least squares on a few points (they are exact).
    k = idx[:: max(1, idx.size // 50)]
    E, *_ = np.linalg.lstsq(P[k], uv_all[k], rcond=None)  # (3, 2): columns e1, e2
    v = E @ m
    return v / np.linalg.norm(v)


def _wall_from_rim(cap: _Capture, floor: _Floor, rim: _Rim, below_img: np.ndarray, m: np.ndarray, sel: np.ndarray,
                   lim: ContainerLimits):
    """The wall's foot line from the inner edge of its rim, assuming a vertical wall: (nu, c, WallFit);
    or None. ``below_img``: ``_below_rim_image``; ``m`` and ``sel`` as for ``_wall_from_face``."""
    K, rays, z_img, n, e1, e2 = cap.K, cap.rays, cap.z_m, floor.n, floor.e1, floor.e2
    idx = np.flatnonzero(sel)
    if idx.size < 20:
        return None
    v, u = cap.vv[idx], cap.uu[idx]
    k_rim = rim.height_m - floor.d  # the rim plane: n.p + d = H

    def on_rim(u_, v_):
        r = rays[v_, u_]
        t = k_rim / (r @ n)
        p = r * t[:, None]
        return np.stack([p @ e1, p @ e2], axis=1)

    X = on_rim(u, v)
    # Step one pixel toward the inside (-m) along the image axis that runs most across the edge.
    probe = on_rim(np.clip(u + 1, 0, K.width - 1), v) - X
    probe_v = on_rim(u, np.clip(v + 1, 0, K.height - 1)) - X
    gu, gv = float(np.median(probe @ m)), float(np.median(probe_v @ m))
    if abs(gu) >= abs(gv):
        du, dv = (-1 if gu > 0 else 1), 0
    else:
        du, dv = 0, (-1 if gv > 0 else 1)
    u2, v2 = u + du, v + dv
    inside = (u2 >= 0) & (u2 < K.width) & (v2 >= 0) & (v2 < K.height)
    u, v, u2, v2, X = u[inside], v[inside], u2[inside], v2[inside], X[inside]
    edge = below_img[v2, u2]
    if edge.sum() < 20:
        return None
    Xq = on_rim(u2[edge], v2[edge])
    Xp = X[edge]
    step = (Xq - Xp) @ (-m)  # one pixel inward, metres
    # Where the depth jumps (the floor seen past the rim: the inner face is hidden), the edge lies
    # between the two pixel centres on the rim plane, and stereo matching grows the rim by
    # rim_edge_bias_px. Where it does not (the pixel past the edge is on the inner face, seen at a
    # grazing angle), that pixel's own point is on the face: its offset is the wall's (a wall
    # is assumed vertical here).
    zq = z_img[v2[edge], u2[edge]]
    jump = (np.abs(zq - z_img[v[edge], u[edge]]) > lim.edge_jump_m) | (zq <= 0)
    Pq = rays[v2[edge], u2[edge]] * zq[:, None]
    face_off = np.stack([Pq @ e1, Pq @ e2], axis=1) @ m
    off = np.where(jump, (Xp + Xq) / 2 @ m + lim.rim_edge_bias_px * step, face_off)
    along = (Xp + Xq) / 2 @ np.array([-m[1], m[0]])
    keep = np.ones(off.size, bool)
    for _ in range(3):  # a robust line off = a + b * along
        A = np.stack([np.ones(keep.sum()), along[keep]], axis=1)
        coef, *_ = np.linalg.lstsq(A, off[keep], rcond=None)
        r = off - (coef[0] + coef[1] * along)
        mad = float(np.median(np.abs(r[keep]))) * 1.4826 + 1e-4
        keep = np.abs(r) < 3 * mad
    if keep.sum() < 20:
        return None
    # off = m.p = a + b * (t.p) with t = perp(m): the line (m - b t).p = a.
    t = np.array([-m[1], m[0]])
    nu = m - coef[1] * t
    s = np.linalg.norm(nu)
    rms = float(np.sqrt(np.mean(r[keep] ** 2)))
    return nu / s, coef[0] / s, WallFit("", "rim", int(keep.sum()), rms, 0.0)


# --- Picker --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class PickerLimits:
    """Acceptance limits of the picker calibration; defaults say where they come from."""

    size_tolerance: float = 0.10  # measured footprint vs the reference, share; beyond: not the reference
    max_z_spread_m: float = 0.002  # spread (std) of Z_picker over the frames; beyond: the box swings
    bias_range_px: tuple[float, float] = EDGE_BIAS_RANGE_PX  # what station.toml accepts
    z_range_m: tuple[float, float] = (0.30, 3.0)  # D435 working range at 1280x720 (min Z 0.28 m, datasheet)


@dataclass(frozen=True)
class PickerCalibration:
    """Z_picker and the edge bias from a held reference box, or a reason (falsy)."""

    ok: bool
    reason: str = ""
    z_picker_m: float = math.nan
    edge_bias_px: float = math.nan
    edge_bias_m: float = math.nan
    """The edge bias at the reference's bottom face, metres per side."""
    frames_used: int = 0
    frames_total: int = 0
    z_std_m: float = math.nan
    bias_std_px: float = math.nan
    residual_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    """Median (w, h, d) measured with the new values minus the reference, metres."""

    def __bool__(self) -> bool:
        return self.ok

    @classmethod
    def failure(cls, reason: str, **kwargs) -> PickerCalibration:
        return cls(ok=False, reason=reason, **kwargs)

    def apply(self, config: StationConfig) -> StationConfig:
        if not self.ok:
            raise ValueError(f"picker calibration: nothing to apply ({self.reason})")
        picker = dataclasses.replace(config.picker, z_picker_m=round(self.z_picker_m, 6),
                                     edge_bias_px=round(self.edge_bias_px, 4))
        return dataclasses.replace(config, picker=picker)


def parse_reference(text: str) -> tuple[float, float, float]:
    """'100x100x100' (mm, W x H x D as held) -> metres; ValueError otherwise."""
    parts = str(text).lower().replace("×", "x").split("x")
    try:
        values = tuple(float(p) / 1000.0 for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"expected WxHxD in mm, e.g. 100x100x100, got {text!r}")
    return values  # type: ignore[return-value]


def _with_picker(config: StationConfig, **changes) -> StationConfig:
    return dataclasses.replace(config, picker=dataclasses.replace(config.picker, **changes))


def calibrate_picker(
    frames: list[DepthFrame] | DepthFrame, config: StationConfig, reference_m: tuple[float, float, float],
    limits: PickerLimits | None = None,
) -> PickerCalibration:
    """Z_picker and the edge bias from frames of a reference box (W x H x D, metres) held by the picker.

    The box's bottom face is measured (``measure_object``) with the configured band, or with a wide
    band when that finds nothing; ``Z_picker`` is the value for which the measured ``d`` equals the
    reference's D, and ``edge_bias_px`` the one for which the measured footprint equals W x H (both
    are linear in the measurement, so each follows from two measurements of the frame).
    """
    lim = limits or PickerLimits()
    frames = [frames] if isinstance(frames, DepthFrame) else list(frames)
    if not frames:
        raise ValueError("picker calibration: expected at least one depth frame, got none")
    W_ref, H_ref = max(reference_m[0], reference_m[1]), min(reference_m[0], reference_m[1])
    D_ref = reference_m[2]
    total = len(frames)

    def measure_all(cfg: StationConfig) -> list[ObjectMeasurement]:
        return [measure_object(f, cfg) for f in frames]

    z = config.picker.z_picker_m
    ms = measure_all(_with_picker(config, edge_bias_px=0.0))
    if not any(ms) and all(m.code == NO_OBJECT for m in ms):
        # Nothing in the configured band: look for the box anywhere the D435 sees.
        wide = _with_picker(config, edge_bias_px=0.0, z_picker_m=lim.z_range_m[1],
                            d_obj_m=lim.z_range_m[1] - lim.z_range_m[0])
        found = [m for m in measure_all(wide) if m]
        if found:
            z = float(np.median([m.z_bottom_m for m in found])) + D_ref
            if not (config.picker.d_obj_m < z < lim.z_range_m[1]):
                return PickerCalibration.failure(
                    f"the box found is {z * 1000:.0f} mm from the lens at its top: outside the station's range",
                    frames_total=total)
            ms = measure_all(_with_picker(config, edge_bias_px=0.0, z_picker_m=z))
    good = [m for m in ms if m]
    if not good:
        reasons = sorted({m.reason for m in ms})
        return PickerCalibration.failure(
            f"reference box not found in any of {total} frames ({'; '.join(reasons)})", frames_total=total)
    for _ in range(2):  # d is linear in Z_picker; a second pass re-extracts with the corrected band
        z = float(np.median([z + (D_ref - m.d_m) for m in good]))
        if not (lim.z_range_m[0] < z < lim.z_range_m[1]) or z <= config.picker.d_obj_m:
            return PickerCalibration.failure(
                f"Z_picker {z * 1000:.0f} mm is outside the station's range (d_obj "
                f"{config.picker.d_obj_m * 1000:.0f} mm to {lim.z_range_m[1] * 1000:.0f} mm)", frames_total=total)
        ms = measure_all(_with_picker(config, edge_bias_px=0.0, z_picker_m=z))
        good = [m for m in ms if m]
        if not good:
            return PickerCalibration.failure("reference box lost after correcting Z_picker", frames_total=total)
    cfg0 = _with_picker(config, edge_bias_px=0.0, z_picker_m=z)
    cfg1 = _with_picker(config, edge_bias_px=1.0, z_picker_m=z)
    z_est, biases, per_px = [], [], []
    for f in frames:
        m0 = measure_object(f, cfg0)
        if not m0:
            continue
        if m0.round:
            return PickerCalibration.failure("the reference looks round: hold a box", frames_total=total)
        for got, want in ((m0.w_m, W_ref), (m0.h_m, H_ref)):
            if abs(got - want) > lim.size_tolerance * want:
                return PickerCalibration.failure(
                    f"measured footprint {m0.w_m * 1000:.1f} x {m0.h_m * 1000:.1f} mm does not match the reference "
                    f"{W_ref * 1000:.0f} x {H_ref * 1000:.0f} mm: is the reference box held?", frames_total=total)
        m1 = measure_object(f, cfg1)
        z_est.append(z + (D_ref - m0.d_m))
        dw, dh = m0.w_m - m1.w_m, m0.h_m - m1.h_m  # per pixel of bias, both sides together
        biases.append(((m0.w_m - W_ref) + (m0.h_m - H_ref)) / (dw + dh))
        per_px.append((dw + dh) / 4)
    z_new = float(np.median(z_est))
    bias = float(np.median(biases))
    z_std = float(np.std(z_est))
    bias_std = float(np.std(biases))
    stats = dict(frames_used=len(z_est), frames_total=total, z_std_m=z_std, bias_std_px=bias_std,
                 z_picker_m=z_new, edge_bias_px=bias, edge_bias_m=bias * float(np.median(per_px)))
    if z_std > lim.max_z_spread_m:
        return PickerCalibration.failure(
            f"frames disagree: Z_picker spread {z_std * 1000:.1f} mm (limit {lim.max_z_spread_m * 1000:.0f} mm); "
            "does the box swing?", **stats)
    if not (lim.bias_range_px[0] <= bias <= lim.bias_range_px[1]):
        return PickerCalibration.failure(
            f"edge bias {bias:.2f} px is outside {lim.bias_range_px[0]:g} to {lim.bias_range_px[1]:g} px: "
            "is the reference size right?", **stats)
    check = _with_picker(config, edge_bias_px=bias, z_picker_m=z_new)
    done = [m for m in measure_all(check) if m]
    residual = tuple(float(np.median([getattr(m, k) for m in done])) - ref
                     for k, ref in (("w_m", W_ref), ("h_m", H_ref), ("d_m", D_ref))) if done else (math.nan,) * 3
    return PickerCalibration(ok=True, residual_m=residual, **stats)
