"""Test scenes for the renderer (imported by the test modules of this folder): canonical meshes
filling [-0.5, 0.5]^3, posed in front of the camera by random similarity transforms."""

from __future__ import annotations

import numpy as np
import trimesh

from mirascene.assets.types import PosedObject
from mirascene.geometry.transforms import random_rotation
from mirascene.geometry.types import PinholeCamera, Sim3

MESH_KINDS = ("box", "icosphere", "cylinder")


def canonical_mesh(rng: np.random.Generator, kind: str) -> trimesh.Trimesh:
    """A box / icosphere / cylinder with random proportions, bounding box centred and its
    longest side exactly 1 (so it touches the faces of the canonical cube)."""
    if kind == "box":
        mesh = trimesh.creation.box(extents=rng.uniform(0.2, 1.0, size=3))
    elif kind == "icosphere":
        mesh = trimesh.creation.icosphere(subdivisions=2)
        mesh.apply_scale(rng.uniform(0.3, 1.0, size=3))
    else:
        mesh = trimesh.creation.cylinder(radius=rng.uniform(0.1, 0.5), height=1.0, sections=24)
        mesh.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0, 3), [1, 0, 0]))
    lo, hi = mesh.bounds
    mesh.apply_translation(-(lo + hi) / 2)
    mesh.apply_scale(1.0 / (hi - lo).max())
    return mesh


def random_scene(
    rng: np.random.Generator, objects: int, camera: PinholeCamera
) -> list[PosedObject]:
    """``objects`` random meshes under random Sim3 poses, depth 3..7, inside the view cone."""
    out = []
    tan = np.tan(camera.fov_x / 2)
    for _ in range(objects):
        kind = MESH_KINDS[int(rng.integers(len(MESH_KINDS)))]
        d = rng.uniform(3.0, 7.0)
        t = np.array([*(rng.uniform(-0.6, 0.6, size=2) * d * tan), -d])
        pose = Sim3(rng.uniform(0.6, 1.6), random_rotation(rng), t)
        out.append(PosedObject(canonical_mesh(rng, kind), pose))
    return out


def small_camera() -> PinholeCamera:
    """128 x 96, 55 degrees horizontal field of view."""
    return PinholeCamera.from_fov(np.deg2rad(55.0), 128, 96)
