"""Scenes of boxes and cylinders for the D435 simulator, in a world frame of the caller's choice."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Box:
    """A box centred on its own frame's origin, sides along its frame's axes."""

    size_m: tuple[float, float, float]
    """(sx, sy, sz) side lengths in metres along the box frame's x, y, z."""
    T_world_box: np.ndarray
    """(4, 4) pose of the box frame in the world frame."""


@dataclass(frozen=True)
class Cylinder:
    """A cylinder centred on its own frame's origin, axis along its frame's z."""

    radius_m: float
    height_m: float
    T_world_cylinder: np.ndarray
    """(4, 4) pose of the cylinder frame in the world frame."""


Shape = Box | Cylinder


def shape_mesh(shape: Shape):
    """open3d legacy TriangleMesh of ``shape`` in the world frame."""
    import open3d as o3d

    if isinstance(shape, Box):
        sx, sy, sz = shape.size_m
        mesh = o3d.geometry.TriangleMesh.create_box(sx, sy, sz)
        mesh.translate((-sx / 2, -sy / 2, -sz / 2))
        T = shape.T_world_box
    else:
        # 96 facets keep the polygon within 0.03 mm of a 65 mm can's true outline.
        mesh = o3d.geometry.TriangleMesh.create_cylinder(shape.radius_m, shape.height_m, resolution=96, split=1)
        T = shape.T_world_cylinder
    mesh.transform(np.asarray(T, dtype=np.float64))
    return mesh
