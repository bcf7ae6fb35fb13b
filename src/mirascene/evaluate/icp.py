"""Rigid point-cloud registration: the evaluation protocol's alignment primitive.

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

Each ICP iteration is that of Besl & McKay (1992) / Open3D's ``registration_icp``: correspondences
are nearest target points within ``max_distance`` (a k-d tree), the update is the closed-form
rigid fit (point-to-point, Umeyama 1991 without scale) or the linearised least squares of
Chen & Medioni (1992) (point-to-plane, ``min sum_i w_i ((R p_i + t - q_i) . n_i)^2``), and the
loop stops when fitness and inlier RMSE both change by less than ``tolerance``. ``fitness`` is
the fraction of source points with a correspondence, ``inlier_rmse`` the RMS distance over them.

:func:`robust_icp` works in the joint bounding box of both clouds scaled to unit longest side,
so that its distances (``voxel`` and the multiples of it) are relative, and returns the transform
in the input units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from mirascene.geometry.closed_form import umeyama
from mirascene.geometry.transforms import axis_angle_to_matrix, project_to_rotation
from mirascene.geometry.types import Sim3

__all__ = [
    "IcpResult",
    "RobustIcpConfig",
    "RobustIcpResult",
    "estimate_normals",
    "icp_point_to_plane",
    "icp_point_to_point",
    "robust_icp",
    "trimmed_chamfer",
    "voxel_downsample",
]

Stage = Literal["fine", "coarse", "identity"]


@dataclass(frozen=True)
class RobustIcpConfig:
    """Settings of :func:`robust_icp`; distances are fractions of the joint box's longest side.

    The defaults are those of the official release's evaluator.
    """

    voxel: float = 0.03
    """Voxel size of the downsampled clouds (seed and coarse stages)."""
    iterations: int = 80
    """Budget: seeds get ``max(10, it // 4)``, coarse ``max(10, it // 2)``, fine the rest."""
    yaw_candidates: int = 8
    """Rotations about the up axis, evenly spaced from 0."""
    yaw_pivot: Literal["box", "centroid"] = "box"
    """Where the yaw seeds turn: ``box``, about the joint bounding-box centre of source and
    target with no translation (the release's); ``centroid``, about the source centroid and
    then moved onto the target centroid (this project's earlier seeds, kept for comparison:
    when the two clouds' point densities differ, e.g. a prediction missing or thickening a
    part, the centroids do not correspond and the seed starts off by their offset)."""
    top_k: int = 3
    """Yaw candidates refined by a seed ICP."""
    trim: float = 0.2
    """Fraction of the largest nearest-neighbour distances dropped by the pre-score."""
    prescore_points: int = 2000
    """Stride subsample of each cloud for the pre-score."""
    coarse_distance: float = 2.5
    """Correspondence radius of seed and coarse ICP, in voxels."""
    fine_distance: float = 1.0
    """Correspondence radius of the fine point-to-plane ICP, in voxels (1.5 point-to-point)."""
    tukey: float = 1.5
    """Tukey loss width of the fine stage, in voxels."""
    normal_neighbours: int = 30
    """Neighbours of the PCA normal estimate (within ``3 voxel``)."""
    fine_points: int | None = None
    """Stride subsample of the source in the fine stage (None: all points)."""
    tolerance: float = 1e-6
    """Convergence: change of fitness and of inlier RMSE per iteration."""

    def __post_init__(self) -> None:
        if not (self.voxel > 0 and self.yaw_candidates >= 1 and 1 <= self.top_k):
            raise ValueError(f"need voxel > 0, yaw_candidates >= 1 and top_k >= 1: {self}")
        if not 0 <= self.trim < 1:
            raise ValueError(f"trim must be in [0, 1), got {self.trim}")
        if self.yaw_pivot not in ("box", "centroid"):
            raise ValueError(f"yaw_pivot must be 'box' or 'centroid', got {self.yaw_pivot!r}")


@dataclass(frozen=True)
class IcpResult:
    """A rigid transform ``x -> R x + t`` found by ICP, with its final correspondence stats."""

    rotation: np.ndarray
    """``(3, 3)``."""
    translation: np.ndarray
    """``(3,)``."""
    fitness: float
    """Fraction of source points with a target point within ``max_distance``."""
    inlier_rmse: float
    """RMS distance over those correspondences (0 when there are none)."""
    iterations: int

    @property
    def transform(self) -> Sim3:
        return Sim3(1.0, self.rotation, self.translation)

    @property
    def matrix(self) -> np.ndarray:
        return self.transform.matrix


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


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Centroids ``(M, 3)`` of the points ``(N, 3)`` in each occupied cell of a grid of side
    ``voxel`` whose cells start half a voxel below the points' minimum corner (the cells of
    Open3D's ``voxel_down_sample``, so that both give the same points)."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0 or not voxel > 0:
        return points.copy()
    cells = np.floor((points - points.min(0)) / voxel + 0.5).astype(np.int64)
    dims = cells.max(0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    sums = np.stack([np.bincount(inverse, points[:, i], len(counts)) for i in range(3)], 1)
    return sums / counts[:, None]


def estimate_normals(
    points: np.ndarray, neighbours: int = 30, radius: float = np.inf, chunk: int = 32768
) -> np.ndarray:
    """Unit normals ``(N, 3)`` by local PCA (Hoppe et al. 1992): the eigenvector of the
    smallest eigenvalue of the covariance of the ``neighbours`` nearest points within
    ``radius``; 0 where fewer than 3 neighbours are found. Signs are arbitrary (ICP's
    point-to-plane residual does not depend on them)."""
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    out = np.zeros((n, 3))
    k = min(int(neighbours), n)
    if k < 3:
        return out
    tree = cKDTree(points)
    for lo in range(0, n, chunk):
        dist, idx = tree.query(points[lo : lo + chunk], k=k, distance_upper_bound=radius)
        valid = np.isfinite(dist)
        nb = points[np.minimum(idx, n - 1)] * valid[..., None]
        count = valid.sum(1)
        mean = nb.sum(1) / np.maximum(count, 1)[:, None]
        centred = (nb - mean[:, None]) * valid[..., None]
        cov = np.einsum("nki,nkj->nij", centred, centred)
        _, vecs = np.linalg.eigh(cov)
        out[lo : lo + chunk] = np.where((count >= 3)[:, None], vecs[..., 0], 0.0)
    return out


def trimmed_chamfer(a: np.ndarray, b: np.ndarray, trim: float = 0.2, points: int = 2000) -> float:
    """Outlier-tolerant symmetric Chamfer score used to rank yaw candidates.

    ``mean_{(1-trim) |A'|} d(a, B') + mean_{(1-trim) |B'|} d(b, A')``: each direction's mean
    over its smallest ``1 - trim`` fraction of Euclidean nearest-neighbour distances, on
    deterministic stride subsamples ``A', B'`` of at most ``points`` points each.
    """
    a, b = _stride(np.asarray(a, float), points), _stride(np.asarray(b, float), points)
    total = 0.0
    for x, y in ((a, b), (b, a)):
        d = np.sort(cKDTree(y).query(x)[0])
        total += float(d[: max(1, int(len(d) * (1.0 - trim)))].mean())
    return total


def icp_point_to_point(
    source: np.ndarray,
    target: np.ndarray,
    max_distance: float,
    init: np.ndarray | None = None,
    iterations: int = 30,
    tolerance: float = 1e-6,
    target_tree: cKDTree | None = None,
) -> IcpResult:
    """Point-to-point ICP of ``source (N, 3)`` onto ``target (M, 3)`` from ``init (4, 4)``.

    Each iteration pairs every transformed source point with its nearest target point within
    ``max_distance`` and takes the rigid least-squares update
    ``argmin_{R, t} sum ||R p_i + t - q_i||^2`` (Umeyama 1991 without scale).
    """
    return _icp(source, target, None, max_distance, init, iterations, tolerance, None, target_tree)


def icp_point_to_plane(
    source: np.ndarray,
    target: np.ndarray,
    target_normals: np.ndarray,
    max_distance: float,
    init: np.ndarray | None = None,
    iterations: int = 30,
    tukey: float | None = None,
    tolerance: float = 1e-6,
    target_tree: cKDTree | None = None,
) -> IcpResult:
    """Point-to-plane ICP (Chen & Medioni 1992) with an optional Tukey robust loss.

    Residuals ``r_i = (p_i - q_i) . n_i`` over the nearest-target correspondences within
    ``max_distance`` (targets with a zero normal are skipped); the update solves the
    linearised weighted least squares ``min_x sum_i w_i (J_i x + r_i)^2`` with
    ``J_i = [p_i x n_i, n_i]``, ``x = (omega, t)``, applied as the rotation
    ``Rz(omega_z) Ry(omega_y) Rx(omega_x)`` and ``t`` (Open3D's composition of the step, so
    that both stop at the same point of a flat objective);
    Tukey's biweight ``w_i = (1 - (r_i / k)^2)^2`` for ``|r_i| < k`` (else 0), IRLS weights
    recomputed every iteration; ``w = 1`` when ``tukey`` is None.
    """
    normals = np.asarray(target_normals, dtype=np.float64)
    return _icp(
        source, target, normals, max_distance, init, iterations, tolerance, tukey, target_tree
    )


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
    lo, hi = both.min(0), both.max(0)
    centre, extent = (lo + hi) / 2, float((hi - lo).max())
    extent = extent if extent > 1e-12 else 1.0
    src, dst = (src - centre) / extent, (dst - centre) / extent
    cfg, vox = config, config.voxel

    angles = 2 * np.pi * np.arange(cfg.yaw_candidates) / cfg.yaw_candidates
    mu_s, mu_d = src.mean(0), dst.mean(0)
    inits = []
    for a in angles:  # the joint box centre is the origin here: "box" seeds are pure rotations
        m = np.eye(4)
        m[:3, :3] = axis_angle_to_matrix(up * a)
        if cfg.yaw_pivot == "centroid":
            m[:3, 3] = mu_d - m[:3, :3] @ mu_s
        inits.append(m)
    scores = [trimmed_chamfer(_apply(m, src), dst, cfg.trim, cfg.prescore_points) for m in inits]
    ranked = np.argsort(scores, kind="stable")[: cfg.top_k]

    src_down, dst_down = voxel_downsample(src, vox), voxel_downsample(dst, vox)
    down_tree = cKDTree(dst_down)
    seed_it = max(10, cfg.iterations // 4)
    coarse_it = max(10, cfg.iterations // 2)
    fine_it = max(10, cfg.iterations - coarse_it)
    radius = cfg.coarse_distance * vox
    best, best_score, best_yaw = None, np.inf, 0.0
    for i in ranked:
        res = icp_point_to_point(
            src_down, dst_down, radius, inits[i], seed_it, cfg.tolerance, down_tree
        )
        if _score(res, vox) < best_score:
            best, best_score, best_yaw = res, _score(res, vox), float(np.degrees(angles[i]))
    coarse = icp_point_to_point(
        src_down, dst_down, radius, best.matrix, coarse_it, cfg.tolerance, down_tree
    )

    normals = target_normals
    if normals is None:
        normals = estimate_normals(dst, cfg.normal_neighbours, 3 * vox)
    normals = np.asarray(normals, dtype=np.float64)
    order = _spatial_order(dst)  # cache-friendly queries; the result does not depend on it
    usable = normals.shape == dst.shape and (np.abs(normals).sum(1) > 0).mean() > 0.5
    dst, normals = dst[order], normals[order] if usable else normals
    tree = cKDTree(dst)
    fine_src = src if cfg.fine_points is None else _stride(src, cfg.fine_points)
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
            tree,
        )
    else:
        fine = icp_point_to_point(
            fine_src, dst, 1.5 * vox, coarse.matrix, fine_it, cfg.tolerance, tree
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


def _icp(source, target, normals, max_distance, init, iterations, tolerance, tukey, tree):
    # Points queried and stored in k-d tree order run ~1.5x faster (memory locality); the
    # correspondences, hence the result, do not depend on the order (up to rounding).
    src = np.asarray(source, dtype=np.float64)
    src = src[_spatial_order(src)]
    dst = np.asarray(target, dtype=np.float64)
    if tree is None:
        order = _spatial_order(dst)
        dst, normals = dst[order], None if normals is None else normals[order]
        tree = cKDTree(dst)
    m = np.eye(4) if init is None else np.asarray(init, dtype=np.float64).copy()
    moved = _apply(m, src)
    corr = _correspond(tree, moved, max_distance)
    done = 0
    for done in range(1, int(iterations) + 1):  # noqa: B007 (the count is returned)
        sel, idx, _ = corr
        if len(sel) < 3:
            break
        p, q = moved[sel], dst[idx]
        update = _rigid_step(p, q) if normals is None else _plane_step(p, q, normals[idx], tukey)
        if update is None:
            break
        m = update @ m
        moved = _apply(m, src)
        prev, corr = corr, _correspond(tree, moved, max_distance)
        d_fit = abs(_fitness(prev, src) - _fitness(corr, src))
        if d_fit < tolerance and abs(_rmse(prev) - _rmse(corr)) < tolerance:
            break
    return IcpResult(m[:3, :3].copy(), m[:3, 3].copy(), _fitness(corr, src), _rmse(corr), done)


def _correspond(tree: cKDTree, points: np.ndarray, max_distance: float):
    dist, idx = tree.query(points, distance_upper_bound=max_distance)
    sel = np.flatnonzero(np.isfinite(dist))
    return sel, idx[sel], dist[sel]


def _fitness(corr, src) -> float:
    return len(corr[0]) / max(len(src), 1)


def _rmse(corr) -> float:
    d = corr[2]
    return float(np.sqrt(np.mean(d * d))) if len(d) else 0.0


def _score(res: IcpResult, voxel: float) -> float:
    return res.inlier_rmse + voxel * (1.0 - res.fitness)


def _rigid_step(p: np.ndarray, q: np.ndarray) -> np.ndarray | None:
    fit = umeyama(p, q)
    if bool(fit.degenerate):
        return None
    m = np.eye(4)
    m[:3, :3] = fit.rotation
    m[:3, 3] = q.mean(0) - fit.rotation @ p.mean(0)
    return m


def _plane_step(p, q, n, tukey) -> np.ndarray | None:
    keep = np.abs(n).sum(1) > 0
    p, q, n = p[keep], q[keep], n[keep]
    if len(p) < 6:
        return None
    r = np.einsum("ij,ij->i", p - q, n)
    w = np.ones_like(r)
    if tukey is not None:
        w = np.where(np.abs(r) < tukey, (1 - (r / tukey) ** 2) ** 2, 0.0)
    jac = np.concatenate([np.cross(p, n), n], axis=1)
    a = jac.T @ (jac * w[:, None])
    b = -(jac.T @ (w * r))
    x = np.linalg.lstsq(a, b, rcond=None)[0]
    if not np.isfinite(x).all():
        return None
    m = np.eye(4)
    m[:3, :3] = _euler_zyx(x[:3])
    m[:3, 3] = x[3:]
    return m


def _euler_zyx(angles: np.ndarray) -> np.ndarray:
    """``Rz(c) Ry(b) Rx(a)`` for ``angles = (a, b, c)``: to first order ``I + [angles]_x``."""
    (ca, cb, cc), (sa, sb, sc) = np.cos(angles), np.sin(angles)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _apply(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ m[:3, :3].T + m[:3, 3]


def _spatial_order(points: np.ndarray) -> np.ndarray:
    """A permutation putting nearby points next to each other (the k-d tree's leaf order)."""
    return cKDTree(points).indices if len(points) > 64 else np.arange(len(points))


def _stride(points: np.ndarray, count: int) -> np.ndarray:
    if len(points) <= count:
        return points
    return points[np.linspace(0, len(points) - 1, count).astype(np.int64)]
