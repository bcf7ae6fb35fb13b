"""The ``physics`` stage of the :class:`~mirascene.reconstruction.pipeline.Reconstructor`: the
placed objects handed to :func:`mirascene.physics.run_physics`, after ``align`` and ``mesh``.

The stage couples the objects (floor, support, overlaps), so it is computed for all of them at
once and cached per object under a key of every object's ``align`` and ``mesh`` keys, the
depth, every mask, the floor mask and the physics config
(:func:`mirascene.reconstruction.stages.stage_keys`); each object's record carries the floor.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mirascene.physics import PhysicsConfig, PhysicsObject, PhysicsResult, run_physics
from mirascene.physics.types import Adjustment


def physics_objects(fits: Sequence, meshes: Sequence, pairs: Sequence) -> list:
    """One :class:`PhysicsObject` per object whose fit is ok and whose mesh has faces (with
    the fit's inlier correspondences, for the upright refit); None for the others."""
    out = []
    for fit, mesh, p in zip(fits, meshes, pairs):
        if fit is None or isinstance(fit, Exception) or not fit.ok:
            out.append(None)
            continue
        if mesh is None or len(mesh.faces) == 0:
            out.append(None)
            continue
        canonical = camera = None
        inl = np.asarray(fit.inliers, bool)
        if p is not None and not isinstance(p, Exception) and len(inl) == len(p.canonical):
            canonical, camera = p.canonical[inl], p.camera[inl]
        out.append(PhysicsObject(mesh, fit.transform, canonical, camera, float(fit.threshold)))
    return out


def compute_physics(
    scene, fits: Sequence, meshes: Sequence, pairs: Sequence, config: PhysicsConfig, ks
) -> list[Adjustment]:
    """The stage's results for objects ``ks`` (all objects are adjusted together)."""
    d = scene.depth
    result = run_physics(
        d.pcm,
        d.valid,
        np.asarray(scene.masks, bool),
        d.camera.intrinsics,
        physics_objects(fits, meshes, pairs),
        config,
        getattr(scene, "floor_mask", None),
    )
    return [result.adjustments[k] for k in ks]


def physics_result(adjustments: Sequence[Adjustment]) -> PhysicsResult | None:
    """The scene's :class:`PhysicsResult` back from its per-object records (None: no objects)."""
    if not adjustments or adjustments[0].floor is None:
        return None
    return PhysicsResult(adjustments[0].floor, tuple(adjustments))


__all__ = ["compute_physics", "physics_objects", "physics_result"]
