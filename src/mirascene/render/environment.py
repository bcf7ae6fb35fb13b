"""Environment meshes for :func:`mirascene.render.render`: a ground plane and the pose that
puts a Z-up world under a camera.

Frame choice: :func:`ground_plane` builds the floor in a *Z-up world frame*, the same up axis as
canonical objects, so that an upright object standing on the floor has a rotation about Z only
in world coordinates. The renderer takes everything in the camera frame, so the plane goes in
as ``PosedObject(ground_plane(...), world_to_camera)``, e.g. with :func:`level_camera_pose`;
the objects' poses are then ``world_to_camera`` composed with their world placement.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mirascene.geometry.types import Sim3

__all__ = ["ground_plane", "level_camera_pose"]


def ground_plane(
    height: float = 0.0,
    size: float = 20.0,
    color: Sequence[float] = (0.6, 0.6, 0.6),
    subdivisions: int = 1,
):
    """A square floor ``z = height``, side ``size``, centred on the world Z axis, normal +Z.

    Args:
        height: ``z`` of the plane in the (Z-up) world frame.
        size: side length; the plane covers ``[-size/2, size/2]^2`` in ``x, y``.
        color: RGB in ``[0, 1]``, stored as vertex colours (a ``PosedObject.color`` overrides).
        subdivisions: quads per side (1: two triangles; more only to tessellate).

    Returns:
        ``trimesh.Trimesh`` with ``2 n^2`` triangles, counter-clockwise seen from above.
    """
    import trimesh

    n = int(subdivisions)
    if n < 1 or not size > 0:
        raise ValueError(f"need subdivisions >= 1 and size > 0, got {subdivisions}, {size}")
    g = np.linspace(-size / 2, size / 2, n + 1)
    x, y = np.meshgrid(g, g, indexing="xy")
    vertices = np.stack([x.ravel(), y.ravel(), np.full(x.size, float(height))], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)  # idx[row = y, col = x]
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    faces = np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )
    rgba = np.append(np.clip(np.asarray(color, dtype=np.float64), 0, 1), 1.0)
    colors = np.tile(np.round(rgba * 255).astype(np.uint8), (len(vertices), 1))
    return trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)


def level_camera_pose(height: float, pitch: float = 0.0) -> Sim3:
    """World-to-camera transform of a camera at ``(0, 0, height)`` of a Z-up world, looking
    along world +Y tilted down by ``pitch`` radians, with no roll.

    The camera axes in world coordinates are ``x = (1, 0, 0)``, ``y = (0, sin p, cos p)`` (up)
    and ``z = (0, -cos p, sin p)`` (backwards), so ``p_cam = R (p_world - c)`` with these as
    the rows of ``R``; at ``pitch = 0`` world up is camera +Y and world +Y is camera -Z.
    """
    sp, cp = np.sin(pitch), np.cos(pitch)
    r = np.array([[1.0, 0.0, 0.0], [0.0, sp, cp], [0.0, -cp, sp]])
    return Sim3(1.0, r, -r @ np.array([0.0, 0.0, float(height)]))
