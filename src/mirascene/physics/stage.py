"""The physics stage after ``align``: floor, then support and gravity, then no interpenetration.

    floor      robust plane of the pixels outside every mask (or the floor mask)  -> Floor
    settle     support graph, upright where the fit allows, contact along n       -> poses
    part       overlaps parted, translations first, scale last                    -> poses
    report     per object: the changes and the image motion of its mask pixels    -> Adjustment

The reprojection change of object ``k`` is, over its visible mask pixels ``u`` with camera
points ``P(u)``, ``|pi(T'_k T_k^-1 P(u)) - pi(P(u))|`` in pixels: how far the adjusted pose moves
the surface the image shows. One object that fails (no mesh, no fit) is skipped; the scene goes
on.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mirascene.geometry.camera import project_points
from mirascene.geometry.types import Sim3
from mirascene.physics.config import PhysicsConfig
from mirascene.physics.floor import estimate_floor
from mirascene.physics.penetration import resolve_overlaps
from mirascene.physics.solids import make_solid
from mirascene.physics.support import rotation_change_deg, settle
from mirascene.physics.types import Adjustment, PhysicsObject, PhysicsResult


def visible_points(pcm: np.ndarray, valid: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``(M, 3)`` finite camera points of the valid pixels of ``mask``."""
    p = np.asarray(pcm, dtype=np.float64)[np.asarray(mask, bool) & np.asarray(valid, bool)]
    return p[np.isfinite(p).all(axis=1)]


def reprojection_change(points: np.ndarray, before: Sim3, after: Sim3, K: np.ndarray):
    """``(M,)`` pixels that each visible camera point moves in the image when its object goes
    from pose ``before`` to ``after`` (``pi(T' T^-1 P) - pi(P)``)."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0:
        return np.zeros(0)
    moved = after.apply(before.inverse().apply(pts))
    return np.linalg.norm(project_points(moved, K).uv - project_points(pts, K).uv, axis=1)


def run_physics(
    pcm: np.ndarray,
    valid: np.ndarray,
    masks: np.ndarray,
    intrinsics: np.ndarray,
    objects: Sequence[PhysicsObject | None],
    config: PhysicsConfig | None = None,
    floor_mask: np.ndarray | None = None,
) -> PhysicsResult:
    """The stage on one scene: ``(H, W, 3)`` PCM, ``(H, W)`` validity, ``(K, H, W)`` masks,
    ``(3, 3)`` intrinsics and one :class:`PhysicsObject` per mask (None: not placed)."""
    cfg = config or PhysicsConfig()
    floor = estimate_floor(pcm, valid, masks, cfg.floor, floor_mask)
    pen = cfg.penetration
    solids = [
        None if o is None else make_solid(o.mesh, pen.resolution, pen.max_points, seed=k)
        for k, o in enumerate(objects)
    ]
    settled = settle(objects, solids, floor, cfg.support)
    visible = [visible_points(pcm, valid, m) for m in masks]
    parted = resolve_overlaps(
        solids, [None if s is None else s.pose for s in settled], visible, intrinsics, floor, pen
    )
    adjustments = []
    for k, o in enumerate(objects):
        s, pose = settled[k], parted.poses[k]
        if o is None or s is None or pose is None:
            adjustments.append(Adjustment(k, "skipped", None, None, floor=floor))
            continue
        px = reprojection_change(visible[k], o.pose, pose, intrinsics)
        same = np.allclose(pose.matrix, o.pose.matrix, rtol=0, atol=1e-12)
        adjustments.append(
            Adjustment(
                index=k,
                status="unchanged" if same else "adjusted",
                original=o.pose,
                adjusted=pose,
                support=s.support,
                gap=s.gap,
                upright=s.upright,
                rotation_change_deg=rotation_change_deg(o.pose, pose),
                translation_change=float(np.linalg.norm(pose.translation - o.pose.translation)),
                scale_change=pose.scale / o.pose.scale,
                reprojection_mean_px=float(px.mean()) if len(px) else 0.0,
                reprojection_max_px=float(px.max()) if len(px) else 0.0,
                overlap_after=parted.overlap[k],
                floor=floor,
            )
        )
    return PhysicsResult(floor, tuple(adjustments))


__all__ = ["reprojection_change", "run_physics", "visible_points"]
