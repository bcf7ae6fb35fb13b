"""Rigid point-cloud registration primitives: ICP point-to-point and point-to-plane, voxel
downsampling, normals, a trimmed Chamfer pre-score (the robust ICP of the evaluation protocol,
:mod:`mirascene.evaluate.robust_icp`, is built from them).

Each ICP iteration is that of Besl & McKay (1992) / Open3D's ``registration_icp``: correspondences
are nearest target points within ``max_distance`` (a k-d tree, re-queried only where
:class:`~mirascene.evaluate.nearest.NearestCache` cannot vouch for them), the update is the
closed-form rigid fit (point-to-point, Umeyama 1991 without scale) or the linearised least
squares of Chen & Medioni (1992) (point-to-plane, ``min sum_i w_i ((R p_i + t - q_i) . n_i)^2``),
and the loop stops when fitness and inlier RMSE both change by less than ``tolerance``.
``fitness`` is the fraction of source points with a correspondence, ``inlier_rmse`` the RMS
distance over them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from mirascene.evaluate.nearest import NearestCache
from mirascene.geometry.closed_form import umeyama
from mirascene.geometry.types import Sim3

__all__ = [
    "IcpResult",
    "apply_rigid",
    "estimate_normals",
    "icp_point_to_plane",
    "icp_point_to_point",
    "spatial_order",
    "stride_subsample",
    "trimmed_chamfer",
    "voxel_downsample",
]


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
    a, b = (
        stride_subsample(np.asarray(a, float), points),
        stride_subsample(np.asarray(b, float), points),
    )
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


def _icp(source, target, normals, max_distance, init, iterations, tolerance, tukey, tree):
    # Points queried and stored in k-d tree order run ~1.5x faster (memory locality); the
    # correspondences, hence the result, do not depend on the order (up to rounding).
    src = np.asarray(source, dtype=np.float64)
    src = src[spatial_order(src)]
    dst = np.asarray(target, dtype=np.float64)
    if tree is None:
        order = spatial_order(dst)
        dst, normals = dst[order], None if normals is None else normals[order]
        tree = cKDTree(dst)
    m = np.eye(4) if init is None else np.asarray(init, dtype=np.float64).copy()
    moved = apply_rigid(m, src)
    nearest = NearestCache(tree, dst, max_distance)
    corr = nearest.update(moved)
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
        moved = apply_rigid(m, src)
        prev, corr = corr, nearest.update(moved)
        d_fit = abs(_fitness(prev, src) - _fitness(corr, src))
        if d_fit < tolerance and abs(_rmse(prev) - _rmse(corr)) < tolerance:
            break
    return IcpResult(m[:3, :3].copy(), m[:3, 3].copy(), _fitness(corr, src), _rmse(corr), done)


def _fitness(corr, src) -> float:
    return len(corr[0]) / max(len(src), 1)


def _rmse(corr) -> float:
    d = corr[2]
    return float(np.sqrt(np.mean(d * d))) if len(d) else 0.0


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


def apply_rigid(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(N, 3)`` points moved by the 4x4 rigid matrix ``m``: ``x -> R x + t``."""
    return points @ m[:3, :3].T + m[:3, 3]


def spatial_order(points: np.ndarray) -> np.ndarray:
    """A permutation putting nearby points next to each other (the k-d tree's leaf order)."""
    return cKDTree(points).indices if len(points) > 64 else np.arange(len(points))


def stride_subsample(points: np.ndarray, count: int) -> np.ndarray:
    """At most ``count`` of ``points (N, 3)``, evenly strided (all of them when ``N <= count``)."""
    if len(points) <= count:
        return points
    return points[np.linspace(0, len(points) - 1, count).astype(np.int64)]
