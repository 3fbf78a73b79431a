"""Object measurement from the picker camera's depth frame (paper Algorithm 1).

Two variants share steps (1)-(2), the error codes and the output:

- ``measure_object_paper``: the paper's steps (3)-(4) as written: the minimum-area rectangle of the
  contour in pixels, one scale factor ``S = z_avg / f`` and the image centre as the optical axis.
- ``measure_object``: the station's measurement. It fits the bottom face as a plane (rejecting
  flying pixels, side faces of off-axis objects and hot pixels as off-plane points), intersects the
  face's boundary pixels with that plane to get metric points, places each side of the rectangle
  with sub-pixel accuracy, and uses the real principal point. Round footprints (bottles, cans)
  are fitted as circles and reported as their bounding square.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from smartpack.depth_noise import depth_rms_m, disparity_px
from smartpack.geometry import DepthFrame
from smartpack.station import CameraConfig, PickerConfig, StationConfig

# Error codes of the paper's Algorithm 1.
OK = 0
NO_FRAME = -1  # no usable depth frame
NO_OBJECT = -2  # no contour above A_min in the depth band
OUT_OF_FRAME = -3  # the object's contour touches the frame border

# A frame with fewer valid pixels than this share is not a usable D435 frame (step 1).
MIN_VALID_FRACTION = 0.001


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
    w_m: float = math.nan
    h_m: float = math.nan
    d_m: float = math.nan
    phi_rad: float = math.nan
    px_m: float = math.nan
    py_m: float = math.nan
    center_x_m: float = math.nan
    """Footprint centre in the camera frame, at the object's bottom face."""
    center_y_m: float = math.nan
    z_bottom_m: float = math.nan
    """Depth of the object's bottom face below its centre, from the lens."""
    round: bool = False
    """True when the footprint was fitted as a circle (reported as its bounding square)."""

    def __bool__(self) -> bool:
        return self.code == OK

    @classmethod
    def failure(cls, code: int, reason: str) -> ObjectMeasurement:
        return cls(code=code, reason=reason)


def wrap_half_turn(angle_rad: float) -> float:
    """The angle of an undirected line, in (-pi/2, pi/2]."""
    a = math.remainder(angle_rad, math.pi)
    return math.pi / 2 if a <= -math.pi / 2 + 1e-12 else a


def pick_point_in_object(center_x_m: float, center_y_m: float, phi_rad: float) -> tuple[float, float]:
    """(px, py): the optical axis (camera x = y = 0) in the object frame centred at ``center``."""
    c, s = math.cos(phi_rad), math.sin(phi_rad)
    return -(center_x_m * c + center_y_m * s), -(-center_x_m * s + center_y_m * c)


_OPTICAL_AXIS = np.array([0.0, 0.0, 1.0])


def _result(
    w: float, h: float, phi: float, bottom_center: np.ndarray, z_picker_m: float,
    normal: np.ndarray = _OPTICAL_AXIS, round_: bool = False,
) -> ObjectMeasurement:
    """The measurement of a footprint ``w x h`` at ``phi`` whose bottom face centre is ``bottom_center``.

    ``normal`` is the bottom face's unit normal (camera frame, pointing away from the lens); a
    swinging object tips it. The picker holds the top face at (0, 0, Z_picker), so ``d`` is the
    distance from the bottom face to that point along the normal, and the pick point is that point
    in the object's own axes.
    """
    if h > w:
        w, h, phi = h, w, phi + math.pi / 2
    phi = wrap_half_turn(phi)
    to_picker = np.array([0.0, 0.0, z_picker_m]) - bottom_center
    e_u = np.array([math.cos(phi), math.sin(phi), 0.0])
    e_u -= normal * (e_u @ normal)  # the w axis, lifted onto the tipped face
    e_u /= np.linalg.norm(e_u)
    e_v = np.cross(normal, e_u)
    return ObjectMeasurement(
        code=OK, w_m=float(w), h_m=float(h), d_m=float(to_picker @ normal), phi_rad=float(phi),
        px_m=float(to_picker @ e_u), py_m=float(to_picker @ e_v),
        center_x_m=float(bottom_center[0]), center_y_m=float(bottom_center[1]),
        z_bottom_m=float(bottom_center[2]), round=round_,
    )


@dataclass(frozen=True)
class _Extraction:
    contour: np.ndarray  # (N, 1, 2) int32 pixel contour of the object, full frame
    band: np.ndarray  # (H, W) uint8 mask of the depth band, 255 inside


def _extract(
    frame: DepthFrame | None, picker: PickerConfig, camera: CameraConfig, band_aware: bool
) -> _Extraction | ObjectMeasurement:
    """Steps (1)-(2): the largest in-band contour above A_min, or a failure."""
    if frame is None:
        return ObjectMeasurement.failure(NO_FRAME, "no depth frame")
    raw = frame.depth_raw
    n_valid = cv2.countNonZero(raw)
    if n_valid < MIN_VALID_FRACTION * raw.size:
        return ObjectMeasurement.failure(NO_FRAME, f"depth frame has {n_valid} valid pixels of {raw.size}")
    scale = frame.depth_scale_m
    # Strict band Z_picker - D_obj < d < Z_picker, in z16 counts.
    z_hi = picker.z_picker_m
    if band_aware:
        # The picker's own face sits at Z_picker: its noise (3 sigma) would spill into the band
        # around small objects. Objects thinner than that cannot be told from the picker anyway.
        z_hi -= 3.0 * depth_rms_m(z_hi, frame.intrinsics.fx, camera.baseline_m, camera.subpixel_rms_px)
    lo = math.floor((picker.z_picker_m - picker.d_obj_m) / scale + 1e-9) + 1
    hi = math.ceil(z_hi / scale - 1e-9) - 1
    band = cv2.inRange(raw, lo, hi)
    contours, _ = cv2.findContours(band, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    K = frame.intrinsics
    # A_min in pixels is largest for the nearest object; filter loosely at the far end of the band,
    # then check the chosen contour's area at its own depth.
    min_px_far = picker.a_min_m2 * K.fx * K.fy / picker.z_picker_m**2
    candidates = sorted(
        ((cv2.contourArea(c), c) for c in contours if len(c) >= 3), key=lambda ac: ac[0], reverse=True
    )
    for area_px, contour in candidates:
        if area_px <= min_px_far:
            break
        x, y, w, h = cv2.boundingRect(contour)
        roi = raw[y : y + h, x : x + w]
        z_med = float(np.median(roi[band[y : y + h, x : x + w] > 0])) * scale
        if area_px * z_med**2 / (K.fx * K.fy) <= picker.a_min_m2:
            continue
        H, W = raw.shape
        if x <= 0 or y <= 0 or x + w >= W or y + h >= H:
            return ObjectMeasurement.failure(OUT_OF_FRAME, "the object touches the frame border")
        if band_aware:
            # The D435's left-imager reference gives no depth in a band f*B/z wide on the left:
            # an object reaching into it is cut off just as at the border.
            band_px = disparity_px(z_med, K.fx, camera.baseline_m)
            if x <= band_px + 1:
                return ObjectMeasurement.failure(
                    OUT_OF_FRAME, "the object reaches the sensor's invalid band on the left edge"
                )
        return _Extraction(contour=contour, band=band)
    return ObjectMeasurement.failure(NO_OBJECT, "no object in the depth band")


def measure_object_paper(frame: DepthFrame | None, config: StationConfig) -> ObjectMeasurement:
    """Algorithm 1 as the paper writes it (pixel rectangle, one scale factor, image centre as axis)."""
    picker = config.picker
    ext = _extract(frame, picker, config.picker_camera, band_aware=False)
    if isinstance(ext, ObjectMeasurement):
        return ext
    x, y, w, h = cv2.boundingRect(ext.contour)
    filled = np.zeros((h, w), np.uint8)
    cv2.drawContours(filled, [ext.contour - np.array([x, y])], -1, 255, thickness=cv2.FILLED)
    inside = (filled > 0) & (ext.band[y : y + h, x : x + w] > 0)
    z_avg = float(frame.depth_raw[y : y + h, x : x + w][inside].mean()) * frame.depth_scale_m
    S = z_avg / frame.intrinsics.fx  # metres per pixel at the object's depth
    corners = cv2.boxPoints(cv2.minAreaRect(ext.contour))
    e1, e2 = corners[1] - corners[0], corners[2] - corners[1]
    phi = math.atan2(e1[1], e1[0])
    c = corners.mean(axis=0)
    H, W = frame.depth_raw.shape
    # The paper takes the image centre (W/2, H/2) as the optical axis.
    cx, cy = (c[0] - W / 2) * S, (c[1] - H / 2) * S
    return _result(np.linalg.norm(e1) * S, np.linalg.norm(e2) * S, phi, np.array([cx, cy, z_avg]), picker.z_picker_m)


def measure_object(frame: DepthFrame | None, config: StationConfig) -> ObjectMeasurement:
    """Algorithm 1 with a metric, sub-pixel fit of the bottom face (module docstring)."""
    picker = config.picker
    ext = _extract(frame, picker, config.picker_camera, band_aware=True)
    if isinstance(ext, ObjectMeasurement):
        return ext
    K = frame.intrinsics
    raw_full = frame.depth_raw
    x0, y0, w0, h0 = cv2.boundingRect(ext.contour)
    x0, y0 = max(x0 - 2, 0), max(y0 - 2, 0)
    x1, y1 = min(x0 + w0 + 4, raw_full.shape[1]), min(y0 + h0 + 4, raw_full.shape[0])
    raw = raw_full[y0:y1, x0:x1]
    filled = np.zeros(raw.shape, np.uint8)
    cv2.drawContours(filled, [ext.contour - np.array([x0, y0])], -1, 255, thickness=cv2.FILLED, offset=(0, 0))
    obj = (filled > 0) & (ext.band[y0:y1, x0:x1] > 0)

    scale = frame.depth_scale_m
    z_med = float(np.median(raw[obj])) * scale
    cam = config.picker_camera
    sigma_m = depth_rms_m(z_med, K.fx, cam.baseline_m, cam.subpixel_rms_px)
    tol_m = max(4.0 * sigma_m, 2.0 * scale)
    # Flying pixels sit between two surfaces: far from the median of their neighbourhood.
    median = cv2.medianBlur(raw, 3)
    steady = np.abs(raw.astype(np.int32) - median.astype(np.int32)) * scale < tol_m
    cand = obj & steady

    # The bottom face is the nearest surface; side faces of off-axis objects are farther.
    v, u = np.nonzero(cand)
    z = raw[v, u].astype(np.float64) * scale
    if z.size < 10:
        return ObjectMeasurement.failure(NO_OBJECT, "too few steady depth pixels on the object")
    near = z < -_upper(-z[:: max(1, z.size // 2000)], 0.95) + 3.0 * tol_m
    # A plane n.P = k seen through a pinhole has 1/z linear in (u, v): fit that, twice.
    uu, vv = u + x0, v + y0
    A = np.stack([uu, vv, np.ones_like(uu)], axis=1).astype(np.float64)
    inv_z = 1.0 / z
    inliers = near
    for _ in range(2):
        idx = np.flatnonzero(inliers)
        idx = idx[:: max(1, idx.size // 4000)]  # a few thousand points fix three coefficients
        coef, *_ = np.linalg.lstsq(A[idx], inv_z[idx], rcond=None)
        z_fit = 1.0 / (A @ coef)
        inliers = np.abs(z - z_fit) < tol_m
    face = np.zeros(raw.shape, np.uint8)
    face[v[inliers], u[inliers]] = 255
    n, labels, stats, _ = cv2.connectedComponentsWithStats(face, connectivity=8)
    if n < 2:
        return ObjectMeasurement.failure(NO_OBJECT, "no planar bottom face found")
    face = np.where(labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])), 255, 0).astype(np.uint8)
    contours, _ = cv2.findContours(face, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    boundary = max(contours, key=len)[:, 0, :].astype(np.float64) + np.array([x0, y0])

    # Boundary pixel centres onto the face plane: metric points in the camera frame.
    zb = 1.0 / (boundary @ coef[:2] + coef[2])
    X = (boundary[:, 0] - K.ppx) / K.fx * zb
    Y = (boundary[:, 1] - K.ppy) / K.fy * zb
    P = np.stack([X, Y], axis=1)
    S = float(np.median(zb)) / K.fx  # metres per pixel on the face
    bias_m = picker.edge_bias_px * S

    # The face plane in the camera frame: 1/z = a*u + b*v + c with u = fx*x/z + ppx, v = fy*y/z + ppy
    # is n . p = 1 with n = (a*fx, b*fy, a*ppx + b*ppy + c).
    a, b, c = coef
    n_plane = np.array([a * K.fx, b * K.fy, a * K.ppx + b * K.ppy + c])
    normal = n_plane / np.linalg.norm(n_plane)

    def bottom_center(cx: float, cy: float) -> np.ndarray:
        return np.array([cx, cy, (1.0 - n_plane[0] * cx - n_plane[1] * cy) / n_plane[2]])

    circle = _fit_circle(P)
    if circle is not None:
        cx, cy, r = circle
        # Boundary pixel centres lie inside the true outline by max(|cos|,|sin|)/2 px, 0.45 px on average.
        r = r + (2 * math.sqrt(2) / math.pi / 2) * S - bias_m
        return _result(2 * r, 2 * r, 0.0, bottom_center(cx, cy), picker.z_picker_m, normal, round_=True)

    theta = _rectangle_angle(P, S)
    cu, su = math.cos(theta), math.sin(theta)
    pu = P @ np.array([cu, su])
    pv = P @ np.array([-su, cu])
    # Boundary pixels lie inside the true edge by max(|cos|,|sin|) px times a uniform [0, 1).
    half = max(abs(cu), abs(su)) / 2 * S
    u_hi, u_lo = _side(pu, S, +1), _side(pu, S, -1)
    v_hi, v_lo = _side(pv, S, +1), _side(pv, S, -1)
    w = u_hi - u_lo + 2 * (half - bias_m)
    h = v_hi - v_lo + 2 * (half - bias_m)
    mu, mv = (u_hi + u_lo) / 2, (v_hi + v_lo) / 2
    cx, cy = mu * cu - mv * su, mu * su + mv * cu
    return _result(w, h, theta, bottom_center(cx, cy), picker.z_picker_m, normal)


# A round footprint's boundary stays within this share of its radius from a fitted circle; a
# square's strays by about 10 %.
_ROUND_RESIDUAL = 0.045


def _fit_circle(P: np.ndarray) -> tuple[float, float, float] | None:
    """(cx, cy, r) in metres of a least-squares circle through (N, 2) points, or None if not round."""
    A = np.column_stack([2 * P, np.ones(len(P))])
    b = (P**2).sum(axis=1)
    (a0, a1, c), *_ = np.linalg.lstsq(A, b, rcond=None)
    r = math.sqrt(max(c + a0 * a0 + a1 * a1, 0.0))
    if r <= 0:
        return None
    residual = np.linalg.norm(P - [a0, a1], axis=1) - r
    return (float(a0), float(a1), r) if residual.std() < _ROUND_RESIDUAL * r else None


def _upper(q: np.ndarray, share: float) -> float:
    """The value that ``share`` of ``q`` lies above (a quantile by partial sort)."""
    k = min(len(q) - 1, max(0, int(round((1.0 - share) * (len(q) - 1)))))
    return float(np.partition(q, k)[k])


def _line_slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y over x."""
    xc = x - x.mean()
    return float((xc * (y - y.mean())).sum() / max((xc * xc).sum(), 1e-18))


def _rectangle_angle(P: np.ndarray, S: float) -> float:
    """Angle in radians of one side of the rectangle outlined by (N, 2) boundary points."""
    corners = cv2.boxPoints(cv2.minAreaRect(P.astype(np.float32)))
    e = corners[1] - corners[0]
    theta = math.atan2(float(e[1]), float(e[0]))
    # Refine: fit the middle part of each side as a line and average the four tilts; the
    # minimum-area rectangle alone follows the few most extreme (noisy) boundary pixels.
    c, s = math.cos(theta), math.sin(theta)
    pu, pv = P @ np.array([c, s]), P @ np.array([-s, c])
    tilts, weights = [], []
    for along, across, sign_of_tilt in ((pv, pu, -1.0), (pu, pv, +1.0)):
        lo, hi = -_upper(-along, 0.99), _upper(along, 0.01)
        mid, half_len = (lo + hi) / 2, (hi - lo) / 2
        middle = np.abs(along - mid) < 0.8 * half_len
        for sign in (+1, -1):
            q = sign * across
            side = middle & (q > _upper(q, 0.01) - 2.0 * S)
            if side.sum() < 5:
                continue
            # A side turned by t from the current axis has slope -tan t (u-sides) or tan t (v-sides).
            tilts.append(sign_of_tilt * math.atan(_line_slope(along[side], across[side])))
            weights.append(side.sum() * half_len**2)
    if tilts:
        theta += float(np.average(tilts, weights=weights))
    return theta


def _side(p: np.ndarray, S: float, sign: int) -> float:
    """Position of the rectangle side at the +/- extreme of projections ``p`` (metres)."""
    q = sign * p
    outer = q > _upper(q, 0.01) - 2.0 * S
    return sign * float(q[outer].mean())


def fuse_measurements(measurements: list[ObjectMeasurement]) -> ObjectMeasurement:
    """The per-field median of several successful measurements of the same held object.

    Each measurement is first re-expressed in the orientation nearest the first one's (the frame
    flips at +/-90 deg, a square's every 90 deg), so that angles and pick points agree.
    """
    good = [m for m in measurements if m]
    if not good:
        return ObjectMeasurement.failure(NO_OBJECT, "no successful measurement to fuse")
    phi0 = good[0].phi_rad
    square = all(m.round or abs(m.w_m - m.h_m) < 0.002 for m in good)
    period = math.pi / 2 if square else math.pi
    fields = {k: [] for k in ("phi", "px", "py", "w", "h", "d", "cx", "cy", "zb")}
    for m in good:
        phi = phi0 + math.remainder(m.phi_rad - phi0, period)
        turn = phi - m.phi_rad  # a multiple of 90 deg: the object axes turn with it
        c, s = math.cos(turn), math.sin(turn)
        fields["phi"].append(phi)
        fields["px"].append(c * m.px_m + s * m.py_m)
        fields["py"].append(-s * m.px_m + c * m.py_m)
        quarter_turns = round(turn / (math.pi / 2)) % 2
        fields["w"].append(m.h_m if quarter_turns else m.w_m)
        fields["h"].append(m.w_m if quarter_turns else m.h_m)
        for key, value in (("d", m.d_m), ("cx", m.center_x_m), ("cy", m.center_y_m), ("zb", m.z_bottom_m)):
            fields[key].append(value)
    med = {k: float(np.median(v)) for k, v in fields.items()}
    w, h, phi, px, py = med["w"], med["h"], med["phi"], med["px"], med["py"]
    if h > w:  # keep w >= h: turn the axes a quarter
        w, h, phi, px, py = h, w, phi + math.pi / 2, py, -px
    wrapped = wrap_half_turn(phi)
    if not math.isclose(wrapped, phi):  # half a turn: both axes flip
        phi, px, py = wrapped, -px, -py
    return ObjectMeasurement(
        code=OK, w_m=w, h_m=h, d_m=med["d"], phi_rad=phi, px_m=px, py_m=py,
        center_x_m=med["cx"], center_y_m=med["cy"], z_bottom_m=med["zb"], round=good[0].round,
    )
