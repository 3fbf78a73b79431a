"""Render z16 depth frames the way an Intel RealSense D435 sees a scene.

The ideal depth comes from open3d's ``RaycastingScene`` through every pixel centre; then the
artefacts of an active-stereo sensor whose depth is referenced to the left imager are applied:

- disparity-domain noise: Gaussian with the subpixel RMS (0.08 px) on the disparity
  ``f * B / z``, which gives the datasheet RMS depth error ``z**2 * 0.08 / (f * B)``;
- disparity quantised to 1/32 px (the D4 ASIC's subpixel resolution);
- no depth where the right imager cannot see the point: the invalid band on the left edge and the
  occlusion shadows left of foreground objects;
- 0-1 px edge fattening of foreground objects, flying pixels and dropouts at depth edges;
- rare hot-noise pixels; no return nearer than the minimum range or beyond the maximum range.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from smartpack.depth_noise import D435_BASELINE_M, D435_SUBPIXEL_RMS_PX, depth_from_disparity_m, disparity_px
from smartpack.geometry import DepthFrame, Intrinsics, invert_T
from smartpack.sim.scene import Shape, shape_mesh


@dataclass(frozen=True)
class D435Model:
    """Artefact parameters of the simulated D435; defaults say where they come from."""

    baseline_m: float = D435_BASELINE_M
    subpixel_rms_px: float = D435_SUBPIXEL_RMS_PX  # disparity noise (smartpack.depth_noise)
    subpixel_steps: int = 32  # D4 ASIC subpixel resolution, 1/32 px
    min_range_m: float = 0.28  # D435 minimum Z at 1280x720 (datasheet, 280 mm)
    max_range_m: float = 10.0  # beyond this the projector pattern is lost
    edge_jump_m: float = 0.015  # a depth step larger than this is an edge for the artefacts below
    fattening_prob: float = 0.5  # each background pixel beside an edge takes the foreground: 0-1 px
    flying_prob: float = 0.25  # a pixel beside an edge gets a depth between the two surfaces
    dropout_prob: float = 0.15  # a pixel beside an edge returns nothing
    hot_pixel_fraction: float = 2e-5  # rare isolated pixels with a random depth
    depth_scale_m: float = 0.001  # z16 unit, D435 default

    @property
    def ideal(self) -> D435Model:
        """The same sensor with no noise or artefacts besides visibility and the z16 unit."""
        return D435Model(
            baseline_m=self.baseline_m, subpixel_rms_px=0.0, subpixel_steps=0, fattening_prob=0.0,
            flying_prob=0.0, dropout_prob=0.0, hot_pixel_fraction=0.0, depth_scale_m=self.depth_scale_m,
        )


RAYS_PER_CALL = 1 << 15
"""Rays per open3d call. Its ``cast_rays`` and ``test_occlusions`` hold the GIL for the whole call
(0.1-0.5 s for a 1280 x 720 frame here): every other thread of the process, a dashboard's event loop
with its websocket keepalive among them, stood still for that long (far longer on a loaded machine).
In slices of this many rays the GIL is free between slices; each ray's result is the same."""


def _sliced(call, rays: np.ndarray) -> np.ndarray:
    """``call(open3d Tensor of rays)`` (a numpy result per ray) on ``rays`` (N, 6) float32, ``RAYS_PER_CALL``
    rays at a time; the results concatenated along N."""
    import open3d as o3d

    parts = [call(o3d.core.Tensor(np.ascontiguousarray(rays[k:k + RAYS_PER_CALL])))
             for k in range(0, len(rays), RAYS_PER_CALL)]
    return np.concatenate(parts) if parts else np.zeros(0, np.float32)


class DepthRenderer:
    """Ray-casts one camera's ideal depth; build once per camera, reuse for every frame."""

    def __init__(self, intrinsics: Intrinsics):
        self.intrinsics = intrinsics
        rays = intrinsics.rays().astype(np.float32)
        self._z_per_t = (1.0 / np.linalg.norm(rays, axis=2)).astype(np.float32)
        self._dirs = rays * self._z_per_t[..., None]

    def ideal_depth(self, shapes: list[Shape], T_world_camera: np.ndarray) -> tuple[np.ndarray, object]:
        """(H, W) float32 depth along the optical axis in metres, inf where no surface; plus the scene."""
        import open3d as o3d

        T_camera_world = invert_T(np.asarray(T_world_camera, dtype=np.float64))
        scene = o3d.t.geometry.RaycastingScene()
        for shape in shapes:
            mesh = shape_mesh(shape).transform(T_camera_world)
            scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        h, w = self.intrinsics.height, self.intrinsics.width
        rays = np.concatenate([np.zeros((h, w, 3), np.float32), self._dirs], axis=2).reshape(-1, 6)
        t_hit = _sliced(lambda r: scene.cast_rays(r)["t_hit"].numpy(), rays).reshape(h, w)
        return t_hit * self._z_per_t, scene

    def right_imager_hidden(self, scene, z_m: np.ndarray, baseline_m: float) -> np.ndarray:
        """(H, W) bool: surface points the right imager (at +baseline along x) cannot see."""
        finite = np.isfinite(z_m)
        points = np.where(finite[..., None], self._dirs / self._z_per_t[..., None] * z_m[..., None], 0.0)
        # Outside the right imager's field of view: the invalid band on the left edge.
        with np.errstate(invalid="ignore", divide="ignore"):
            u_right = (points[..., 0] - baseline_m) / points[..., 2] * self.intrinsics.fx + self.intrinsics.ppx
        hidden = finite & (u_right < -0.5)
        # Blocked on the way to the right imager: occlusion shadows.
        v, u = np.nonzero(finite & ~hidden)
        p = points[v, u].astype(np.float32)
        to_right = np.array([baseline_m, 0.0, 0.0], np.float32) - p
        origin = p + 1e-4 * to_right / np.linalg.norm(to_right, axis=1, keepdims=True)
        rays = np.concatenate([origin, to_right], axis=1)
        blocked = _sliced(lambda r: scene.test_occlusions(r, tnear=0.0, tfar=1.0).numpy(), rays).astype(bool)
        hidden[v[blocked], u[blocked]] = True
        return hidden


def apply_d435_artefacts(
    z_m: np.ndarray, hidden: np.ndarray, fx: float, model: D435Model, rng: np.random.Generator
) -> np.ndarray:
    """(H, W) uint16 z16 frame from ideal depth (metres, inf = no surface) and the hidden mask."""
    far = 100.0
    z = np.where(np.isfinite(z_m), z_m, far).astype(np.float32)
    near3 = cv2.erode(z, np.ones((3, 3), np.uint8))  # nearest surface in each 3x3 neighbourhood
    beside_edge = (z - near3) > model.edge_jump_m
    invalid = hidden | (z >= far)

    if model.fattening_prob > 0:
        fat = beside_edge & (near3 < far) & (rng.random(z.shape) < model.fattening_prob)
        z = np.where(fat, near3, z)
        invalid &= ~fat
        beside_edge &= ~fat
    if model.flying_prob > 0:
        flying = beside_edge & (near3 < far) & (rng.random(z.shape) < model.flying_prob)
        mix = rng.random(z.shape, dtype=np.float32)
        z_back = np.where(z >= far, near3 + 0.3, z)  # no far surface: fly toward 30 cm behind
        z = np.where(flying, near3 + mix * (z_back - near3), z)
        invalid &= ~flying
    if model.dropout_prob > 0:
        invalid |= beside_edge & (rng.random(z.shape) < model.dropout_prob)

    disparity = disparity_px(z, fx, model.baseline_m)
    if model.subpixel_rms_px > 0:
        disparity = disparity + rng.normal(0.0, model.subpixel_rms_px, z.shape).astype(np.float32)
    if model.subpixel_steps > 0:
        disparity = np.round(disparity * model.subpixel_steps) / model.subpixel_steps
    with np.errstate(divide="ignore"):
        z = np.where(disparity > 0, depth_from_disparity_m(disparity, fx, model.baseline_m), np.inf)

    if model.hot_pixel_fraction > 0:
        hot = rng.random(z.shape) < model.hot_pixel_fraction
        z = np.where(hot, rng.uniform(model.min_range_m, 3.0, z.shape), z)
        invalid &= ~hot
    invalid |= (z < model.min_range_m) | (z > model.max_range_m)
    raw = np.round(z / model.depth_scale_m)
    raw[invalid] = 0
    return np.clip(raw, 0, 65535).astype(np.uint16)


class SimulatedD435:
    """One simulated D435: renders ``DepthFrame``s of a scene of shapes."""

    def __init__(
        self,
        intrinsics: Intrinsics,
        T_world_camera: np.ndarray,
        model: D435Model | None = None,
        serial: str = "SIM0000000001",
        rng: np.random.Generator | int | None = None,
    ):
        self.intrinsics = intrinsics
        self.T_world_camera = np.asarray(T_world_camera, dtype=np.float64)
        self.model = model or D435Model()
        self.serial = serial
        self.rng = np.random.default_rng(rng)
        self._renderer = DepthRenderer(intrinsics)
        self._frame_number = 0

    def render(self, shapes: list[Shape], timestamp_s: float | None = None) -> DepthFrame:
        z, scene = self._renderer.ideal_depth(shapes, self.T_world_camera)
        hidden = self._renderer.right_imager_hidden(scene, z, self.model.baseline_m)
        raw = apply_d435_artefacts(z, hidden, self.intrinsics.fx, self.model, self.rng)
        self._frame_number += 1
        ts = self._frame_number / 30.0 if timestamp_s is None else timestamp_s
        return DepthFrame(raw, self.intrinsics, self.model.depth_scale_m, ts, self.serial, self._frame_number)
