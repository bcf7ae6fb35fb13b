"""The evaluation protocol's alignment: a robust rigid ICP.

The paper (Appendix "Normalization and Alignment", after I-Scene, Ling et al. 2025) aligns a
prediction to the ground truth by a *robust ICP*:

1. **yaw sweep** about the evaluation up axis: ``K`` rotations ``R_k = Rot(up, 2 pi k / K)``
   about the centre ``c`` of the joint bounding box of source and target, ``x -> R_k (x - c) + c``
   with no other translation (the release's seeds), pre-scored by a trimmed symmetric Chamfer
   distance on stride-downsampled points;
2. the best few candidates refined by a short **point-to-point ICP** on voxel-downsampled points;
3. from the best seed, a **coarse** point-to-point ICP on the downsampled points, then a **fine**
   point-to-plane ICP at full resolution with a Tukey robust loss on the target's normals (given,
   or estimated by local PCA), falling back to point-to-point where no normals can be had;
4. the rotation projected onto SO(3) and sanity-checked; a failed stage falls back to the
   previous one, and finally to the identity.

:func:`robust_icp` works in the joint bounding box of both clouds scaled to unit longest side,
so that its distances (``voxel`` and the multiples of it) are relative, and returns the transform
in the input units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from mirascene.evaluate.grid import PointGrid
from mirascene.evaluate.icp import (
    IcpResult,
    estimate_normals,
    icp_point_to_plane,
    icp_point_to_point,
    stride_subsample,
    trimmed_chamfer_scores,
    voxel_downsample,
)
from mirascene.evaluate.settings import RobustIcpConfig
from mirascene.geometry.points import column_extent, column_mean
from mirascene.geometry.transforms import axis_angle_to_matrix, project_to_rotation
from mirascene.geometry.types import Sim3

__all__ = ["RobustIcpConfig", "RobustIcpResult", "robust_icp"]

Stage = Literal["fine", "coarse", "identity"]


@dataclass(frozen=True)
class RobustIcpResult:
    """Outcome of :func:`robust_icp`: ``target ~ R source + t`` in the input units."""

    transform: Sim3
    """Rigid (``scale == 1``)."""
    yaw_deg: float
    """The yaw candidate the winning seed started from, degrees in ``[0, 360)``."""
    fitness: float
    """Fitness of the returned stage (joint-box units)."""
    score: float
    """``inlier_rmse + voxel (1 - fitness)`` of the returned stage, joint-box units."""
    stage: Stage
    """Which stage the transform comes from (``fine`` unless a fallback was needed)."""


def robust_icp(
    source: np.ndarray,
    target: np.ndarray,
    up: np.ndarray | None = None,
    target_normals: np.ndarray | None = None,
    config: RobustIcpConfig = RobustIcpConfig(),
) -> RobustIcpResult:
    """Robust rigid alignment of ``source (N, 3)`` onto ``target (M, 3)`` (module docstring).

    Args:
        source, target: the clouds; ``N, M >= 3``.
        up: ``(3,)`` axis of the yaw sweep (default +Z, the world up of the evaluation frame).
        target_normals: ``(M, 3)`` normals of the target for the fine stage (e.g. the face
            normals of surface samples); estimated by :func:`estimate_normals` when None.
        config: :class:`RobustIcpConfig`.

    Returns:
        :class:`RobustIcpResult` with ``target ~ transform.apply(source)``.
    """
    src = np.asarray(source, dtype=np.float64)
    dst = np.asarray(target, dtype=np.float64)
    if len(src) < 3 or len(dst) < 3:
        raise ValueError(f"robust ICP needs >= 3 points per cloud, got {len(src)} and {len(dst)}")
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    both = np.concatenate([src, dst])
    lo, hi = column_extent(both)
    centre, extent = (lo + hi) / 2, float((hi - lo).max())
    extent = extent if extent > 1e-12 else 1.0
    src, dst = (src - centre) / extent, (dst - centre) / extent
    cfg, vox = config, config.voxel

    angles = 2 * np.pi * np.arange(cfg.yaw_candidates) / cfg.yaw_candidates
    mu_s, mu_d = column_mean(src), column_mean(dst)
    inits = []
    for a in angles:  # the joint box centre is the origin here: "box" seeds are pure rotations
        m = np.eye(4)
        m[:3, :3] = axis_angle_to_matrix(up * a)
        if cfg.yaw_pivot == "centroid":
            m[:3, 3] = mu_d - m[:3, :3] @ mu_s
        inits.append(m)
    scores = trimmed_chamfer_scores(src, dst, np.stack(inits), cfg.trim, cfg.prescore_points)
    ranked = np.argsort(scores, kind="stable")[: cfg.top_k]

    src_down, dst_down = voxel_downsample(src, vox), voxel_downsample(dst, vox)
    down_grid = PointGrid.build(dst_down)
    seed_it = max(10, cfg.iterations // 4)
    coarse_it = max(10, cfg.iterations // 2)
    fine_it = max(10, cfg.iterations - coarse_it)
    radius = cfg.coarse_distance * vox
    best, best_score, best_yaw = None, np.inf, 0.0
    for i in ranked:
        res = icp_point_to_point(
            src_down, dst_down, radius, inits[i], seed_it, cfg.tolerance, down_grid
        )
        if _score(res, vox) < best_score:
            best, best_score, best_yaw = res, _score(res, vox), float(np.degrees(angles[i]))
    coarse = icp_point_to_point(
        src_down, dst_down, radius, best.matrix, coarse_it, cfg.tolerance, down_grid
    )

    normals = target_normals
    if normals is None:
        normals = estimate_normals(dst, cfg.normal_neighbours, 3 * vox)
    normals = np.asarray(normals, dtype=np.float64)
    usable = normals.shape == dst.shape and (np.abs(normals).sum(1) > 0).mean() > 0.5
    full_grid = PointGrid.build(dst)
    fine_src = src if cfg.fine_points is None else stride_subsample(src, cfg.fine_points)
    if usable:
        fine = icp_point_to_plane(
            fine_src,
            dst,
            normals,
            cfg.fine_distance * vox,
            coarse.matrix,
            fine_it,
            cfg.tukey * vox,
            cfg.tolerance,
            full_grid,
        )
    else:
        fine = icp_point_to_point(
            fine_src, dst, 1.5 * vox, coarse.matrix, fine_it, cfg.tolerance, full_grid
        )

    for stage, res in (("fine", fine), ("coarse", coarse)):
        finite = np.isfinite(res.rotation).all() and np.isfinite(res.translation).all()
        if finite and np.linalg.norm(res.translation) <= 10.0:  # diverged beyond 10 boxes
            rot = project_to_rotation(res.rotation)
            # back to input units: x -> R (x - c) / e + t  ==>  x -> R x + (e t + c - R c)
            t = extent * res.translation + centre - rot @ centre
            return RobustIcpResult(
                Sim3(1.0, rot, t), best_yaw, res.fitness, _score(res, vox), stage
            )
    return RobustIcpResult(Sim3.identity(), 0.0, 0.0, np.inf, "identity")


def _score(res: IcpResult, voxel: float) -> float:
    return res.inlier_rmse + voxel * (1.0 - res.fitness)
