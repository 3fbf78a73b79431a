"""Rigid transforms, pinhole intrinsics, depth frames and deprojection.

Conventions (docs/conventions.md): camera frames use OpenCV axes (x right, y down, z forward);
a transform ``T_a_b`` maps points from frame b to frame a: ``p_a = T_a_b @ p_b``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of a depth stream (no distortion: the D435 depth stream reports none)."""

    width: int
    height: int
    fx: float
    """Focal length in pixels along x."""
    fy: float
    ppx: float
    """Principal point x in pixels (pixel centres at integer coordinates)."""
    ppy: float

    def __post_init__(self) -> None:
        # The RealSense SDK stores intrinsics as float32: keep exactly what a recording holds, so
        # frames from the simulator, a recording and a camera compare equal.
        for name in ("fx", "fy", "ppx", "ppy"):
            object.__setattr__(self, name, float(np.float32(getattr(self, name))))
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"intrinsics: expected positive width and height, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"intrinsics: expected positive focal lengths, got fx={self.fx}, fy={self.fy}")

    @property
    def K(self) -> np.ndarray:
        """(3, 3) camera matrix."""
        return np.array([[self.fx, 0.0, self.ppx], [0.0, self.fy, self.ppy], [0.0, 0.0, 1.0]])

    def rays(self) -> np.ndarray:
        """(H, W, 3) ray directions with z = 1 through every pixel centre, camera frame."""
        u = (np.arange(self.width) - self.ppx) / self.fx
        v = (np.arange(self.height) - self.ppy) / self.fy
        uu, vv = np.meshgrid(u, v)
        return np.dstack([uu, vv, np.ones_like(uu)])


@dataclass(frozen=True)
class DepthFrame:
    """One depth frame from any source: simulator, recording or live D435."""

    depth_raw: np.ndarray
    """(H, W) uint16 z16 counts; 0 means no return. Multiply by ``depth_scale_m`` for metres."""
    intrinsics: Intrinsics
    depth_scale_m: float
    """Metres per z16 count (the D435 default is 0.001)."""
    timestamp_s: float = 0.0
    serial: str = ""
    frame_number: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "depth_scale_m", float(np.float32(self.depth_scale_m)))  # SDK float32
        raw = self.depth_raw
        if not isinstance(raw, np.ndarray) or raw.dtype != np.uint16 or raw.ndim != 2:
            got = f"{raw.dtype} array of shape {raw.shape}" if isinstance(raw, np.ndarray) else type(raw).__name__
            raise ValueError(f"depth frame: expected a 2-D uint16 (z16) array, got {got}")
        if raw.shape != (self.intrinsics.height, self.intrinsics.width):
            raise ValueError(
                f"depth frame: expected shape {(self.intrinsics.height, self.intrinsics.width)} "
                f"from the intrinsics, got {raw.shape}"
            )
        if not (self.depth_scale_m > 0 and np.isfinite(self.depth_scale_m)):
            raise ValueError(f"depth frame: expected a positive depth scale, got {self.depth_scale_m}")

    @property
    def depth_m(self) -> np.ndarray:
        """(H, W) float32 depth in metres along the optical axis; 0 where there is no return."""
        return self.depth_raw.astype(np.float32) * np.float32(self.depth_scale_m)


def deproject(intrinsics: Intrinsics, u: np.ndarray, v: np.ndarray, z_m: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame points in metres from pixel coordinates and depths along the axis."""
    z = np.asarray(z_m, dtype=np.float64)
    x = (np.asarray(u, dtype=np.float64) - intrinsics.ppx) / intrinsics.fx * z
    y = (np.asarray(v, dtype=np.float64) - intrinsics.ppy) / intrinsics.fy * z
    return np.stack([x, y, z], axis=-1)


def project(intrinsics: Intrinsics, points_camera: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates (u, v) of (N, 3) camera-frame points (z > 0)."""
    p = np.asarray(points_camera, dtype=np.float64)
    return np.stack(
        [p[:, 0] / p[:, 2] * intrinsics.fx + intrinsics.ppx, p[:, 1] / p[:, 2] * intrinsics.fy + intrinsics.ppy],
        axis=-1,
    )


def depth_to_points(
    frame: DepthFrame, stride: int = 1, roi: tuple[int, int, int, int] | None = None, max_depth_m: float | None = None
) -> np.ndarray:
    """(N, 3) camera-frame points in metres of the valid (non-zero) pixels.

    Args:
        stride: every ``stride``-th pixel along both axes.
        roi: ``(u0, v0, u1, v1)`` pixel window (end exclusive); default the whole frame.
        max_depth_m: drop pixels deeper than this.
    """
    u0, v0, u1, v1 = roi if roi is not None else (0, 0, frame.intrinsics.width, frame.intrinsics.height)
    raw = frame.depth_raw[v0:v1:stride, u0:u1:stride]
    keep = raw > 0
    if max_depth_m is not None:
        keep &= raw <= max_depth_m / frame.depth_scale_m
    v, u = np.nonzero(keep)
    z = raw[v, u].astype(np.float64) * frame.depth_scale_m
    return deproject(frame.intrinsics, u * stride + u0, v * stride + v0, z)


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(4, 4) homogeneous transform from a (3, 3) rotation and a (3,) translation in metres."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a (4, 4) rigid transform: ``T_b_a`` from ``T_a_b``."""
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """(N, 3) points in frame a from (N, 3) points in frame b."""
    # Three multiply-adds per output axis: a BLAS call for a 3x3 product is slower here (and much
    # slower with the OPENBLAS_CORETYPE fallbacks some machines set).
    p = np.asarray(points_b)
    R, t = T_a_b[:3, :3], T_a_b[:3, 3]
    out = np.empty(p.shape, dtype=np.result_type(p.dtype, np.float64))
    for i in range(3):
        out[:, i] = p[:, 0] * R[i, 0] + p[:, 1] * R[i, 1] + p[:, 2] * R[i, 2] + t[i]
    return out


def rot_x(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def check_transform(T: np.ndarray, name: str = "transform") -> np.ndarray:
    """Return ``T`` as a float (4, 4) rigid transform, or raise ValueError saying what is wrong."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected a 4x4 matrix, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name}: expected finite values")
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-9):
        raise ValueError(f"{name}: expected last row [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: expected a rotation (orthonormal, det +1) in the upper-left 3x3")
    return T
