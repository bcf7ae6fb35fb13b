"""Rigid point-cloud registration primitives: ICP point-to-point and point-to-plane, voxel
downsampling, normals, a trimmed Chamfer pre-score (the robust ICP of the evaluation protocol,
:mod:`mirascene.evaluate.robust_icp`, is built from them).

Each ICP iteration is that of Besl & McKay (1992) / Open3D's ``registration_icp``: correspondences
are nearest target points within ``max_distance``, the update is the closed-form rigid fit
(point-to-point, Umeyama 1991 without scale) or the linearised least squares of Chen & Medioni
(1992) (point-to-plane, ``min sum_i w_i ((R p_i + t - q_i) . n_i)^2``), and the loop stops when
fitness and inlier RMSE both change by less than ``tolerance``. ``fitness`` is the fraction of
source points with a correspondence, ``inlier_rmse`` the RMS distance over them.

Both updates need only the correspondences' moments (sums of ``p``, ``q``, ``p q^T``, or
``J^T W J`` and ``J^T W r``). With numba, one compiled pass per iteration
(:func:`mirascene.evaluate.kernels.icp_pass`) moves the source, finds the correspondences on a
:class:`~mirascene.evaluate.grid.PointGrid` of the target (each point's 4 nearest targets cached
and re-queried only where the triangle inequality cannot vouch for them) and sums the moments;
without numba (and as the tests' reference) every iteration queries a ``cKDTree`` afresh and
sums them with numpy. Both give the same correspondences, up to exact distance ties, and the
same transform up to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from mirascene.evaluate import grid as _grid
from mirascene.evaluate.grid import PointGrid
from mirascene.geometry.closed_form import similarity_from_moments
from mirascene.geometry.points import column_extent
from mirascene.geometry.types import Sim3

__all__ = [
    "IcpResult",
    "apply_rigid",
    "estimate_normals",
    "icp_point_to_plane",
    "icp_point_to_point",
    "stride_subsample",
    "trimmed_chamfer",
    "trimmed_chamfer_scores",
    "voxel_downsample",
]


MOMENTS = 61
"""Length of a pass's moments vector (layout in :mod:`mirascene.evaluate.kernels`)."""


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
    cells = np.floor((points - column_extent(points)[0]) / voxel + 0.5).astype(np.int64)
    dims = column_extent(cells)[1] + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    inverse, counts = _dense_ranks(keys, int(np.prod(dims.astype(float))))
    sums = np.stack([np.bincount(inverse, points[:, i], len(counts)) for i in range(3)], 1)
    return sums / counts[:, None]


def _dense_ranks(keys: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(keys, return_inverse=True, return_counts=True)[1:]`` for keys in
    ``[0, cells)``: by counting instead of sorting when the cells are few (the downsampling of
    20,480 points then takes 1.5 ms instead of 2.2, of 204,800 8 ms instead of 16)."""
    if cells > 8 * len(keys) + 4096:
        return np.unique(keys, return_inverse=True, return_counts=True)[1:]
    counts = np.bincount(keys, minlength=cells)
    occupied = counts > 0
    rank = np.cumsum(occupied) - 1
    return rank[keys], counts[occupied]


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
    return float(trimmed_chamfer_scores(a, b, np.eye(4)[None], trim, points)[0])


def trimmed_chamfer_scores(
    a: np.ndarray, b: np.ndarray, transforms: np.ndarray, trim: float = 0.2, points: int = 2000
) -> np.ndarray:
    """``(T,)`` :func:`trimmed_chamfer` of ``a`` moved by each rigid ``m`` of ``transforms
    (T, 4, 4)`` and ``b``: one index of each subsample serves every ``m``, since
    ``d(m a', B')`` queries ``B'`` and ``d(b', m A') = d(m^-1 b', A')``."""
    a, b = (
        stride_subsample(np.asarray(a, float), points),
        stride_subsample(np.asarray(b, float), points),
    )
    index_a, index_b = _grid.index(a), _grid.index(b)
    keep = (max(1, int(len(a) * (1.0 - trim))), max(1, int(len(b) * (1.0 - trim))))
    scores = np.empty(len(transforms))
    for i, m in enumerate(np.asarray(transforms, dtype=np.float64)):
        inverse = Sim3(1.0, m[:3, :3], m[:3, 3]).inverse()
        forward = np.sort(_grid.nearest(apply_rigid(m, a), index_b))
        backward = np.sort(_grid.nearest(inverse.apply(b), index_a))
        scores[i] = float(forward[: keep[0]].mean()) + float(backward[: keep[1]].mean())
    return scores


def icp_point_to_point(
    source: np.ndarray,
    target: np.ndarray,
    max_distance: float,
    init: np.ndarray | None = None,
    iterations: int = 30,
    tolerance: float = 1e-6,
    target_grid: PointGrid | None = None,
) -> IcpResult:
    """Point-to-point ICP of ``source (N, 3)`` onto ``target (M, 3)`` from ``init (4, 4)``.

    Each iteration pairs every transformed source point with its nearest target point within
    ``max_distance`` and takes the rigid least-squares update
    ``argmin_{R, t} sum ||R p_i + t - q_i||^2`` (Umeyama 1991 without scale).
    ``target_grid``: a :class:`PointGrid` of ``target``, to share between calls.
    """
    return _icp(source, target, None, max_distance, init, iterations, tolerance, None, target_grid)


def icp_point_to_plane(
    source: np.ndarray,
    target: np.ndarray,
    target_normals: np.ndarray,
    max_distance: float,
    init: np.ndarray | None = None,
    iterations: int = 30,
    tukey: float | None = None,
    tolerance: float = 1e-6,
    target_grid: PointGrid | None = None,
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
        source, target, normals, max_distance, init, iterations, tolerance, tukey, target_grid
    )


def _icp(source, target, normals, max_distance, init, iterations, tolerance, tukey, grid):
    src = np.asarray(source, dtype=np.float64)
    dst = np.asarray(target, dtype=np.float64)
    m = np.eye(4) if init is None else np.asarray(init, dtype=np.float64).copy()
    plane = normals is not None
    if _grid.have_numba():
        passes = _CompiledPasses(src, dst, normals, max_distance, tukey, grid)
    else:
        passes = _ReferencePasses(src, dst, normals, max_distance, tukey)
    mom = passes.run(m)
    done = 0
    for done in range(1, int(iterations) + 1):  # noqa: B007 (the count is returned)
        if mom[0] < 3:
            break
        update = _plane_step(mom) if plane else _rigid_step(mom)
        if update is None:
            break
        m = update @ m
        prev, mom = mom, passes.run(m)
        d_fit = abs(_fitness(prev, src) - _fitness(mom, src))
        if d_fit < tolerance and abs(_rmse(prev) - _rmse(mom)) < tolerance:
            break
    return IcpResult(m[:3, :3].copy(), m[:3, 3].copy(), _fitness(mom, src), _rmse(mom), done)


class _CompiledPasses:
    """Correspondence passes by :func:`mirascene.evaluate.kernels.icp_pass` (module docstring)."""

    def __init__(self, src, dst, normals, max_distance, tukey, grid, k=4, margin=1.5):
        self.grid = PointGrid.build(dst) if grid is None else grid
        self.src = np.ascontiguousarray(src[self.grid.cell_order(src)])  # memory order
        n = len(src)
        self.plane = normals is not None
        normals = np.zeros((1, 3)) if normals is None else normals[self.grid.order]
        self.normals = np.ascontiguousarray(normals, dtype=np.float64)
        self.ref, self.dk = np.empty((n, 3)), np.empty(n)
        self.cand = np.empty((n, k), dtype=np.int64)
        self.near, self.best = np.empty(n), np.empty(n, dtype=np.int64)
        self.max_distance, self.reach = float(max_distance), float(margin * max_distance)
        self.tukey = 0.0 if tukey is None else float(tukey)
        self.fresh, self.queried = True, 0
        self.kernel = _grid.kernels().icp_pass

    def run(self, m: np.ndarray) -> np.ndarray:
        mom = np.empty(MOMENTS)
        rot, trans = np.ascontiguousarray(m[:3, :3]), np.ascontiguousarray(m[:3, 3])
        self.queried += self.kernel(
            self.src, rot, trans, *self.grid.arrays, self.normals, self.ref, self.cand, self.dk,
            self.fresh, self.reach, self.max_distance, self.plane, self.tukey, self.near,
            self.best, mom,
        )  # fmt: skip
        self.fresh = False
        return mom


class _ReferencePasses:
    """Correspondence passes by a fresh ``cKDTree`` query of every point and numpy sums."""

    def __init__(self, src, dst, normals, max_distance, tukey):
        self.src, self.dst, self.normals = src, dst, normals
        self.tree, self.max_distance, self.tukey = cKDTree(dst), float(max_distance), tukey
        self.queried = 0

    def run(self, m: np.ndarray) -> np.ndarray:
        moved = apply_rigid(m, self.src)
        self.queried += len(moved)
        dist, idx = self.tree.query(moved, distance_upper_bound=self.max_distance)
        sel = np.flatnonzero(np.isfinite(dist))
        n = None if self.normals is None else self.normals[idx[sel]]
        return icp_moments(moved[sel], self.dst[idx[sel]], dist[sel], n, self.tukey)


def icp_moments(
    p: np.ndarray,
    q: np.ndarray,
    dist: np.ndarray,
    normals: np.ndarray | None = None,
    tukey: float | None = None,
) -> np.ndarray:
    """The moments of correspondences ``p -> q (K, 3)`` at distances ``dist (K,)`` (layout in
    :mod:`mirascene.evaluate.kernels`): point-to-point ones, or point-to-plane ones when the
    targets' ``normals (K, 3)`` are given (zero normals skipped, Tukey weights of width
    ``tukey``). The numpy reference of the compiled pass's sums."""
    mom = np.zeros(MOMENTS)
    mom[0], mom[1] = len(p), float(dist @ dist)
    if normals is None:
        mom[2:5], mom[5:8] = p.sum(0), q.sum(0)
        mom[8:17] = (p.T @ q).ravel()
        mom[17] = float((p * p).sum())
        return mom
    keep = np.abs(normals).sum(1) > 0
    p, q, n = p[keep], q[keep], normals[keep]
    r = np.einsum("ij,ij->i", p - q, n)
    w = np.ones_like(r)
    if tukey:
        w = np.where(np.abs(r) < tukey, (1 - (r / tukey) ** 2) ** 2, 0.0)
    jac = np.concatenate([np.cross(p, n), n], axis=1)
    mom[18] = len(p)
    mom[19:55] = (jac.T @ (jac * w[:, None])).ravel()
    mom[55:61] = -(jac.T @ (w * r))
    return mom


def _fitness(mom, src) -> float:
    return float(mom[0]) / max(len(src), 1)


def _rmse(mom) -> float:
    return float(np.sqrt(mom[1] / mom[0])) if mom[0] > 0 else 0.0


def _rigid_step(mom: np.ndarray) -> np.ndarray | None:
    n = mom[0]
    if not n > 0:
        return None
    mu_p, mu_q = mom[2:5] / n, mom[5:8] / n
    cov = mom[8:17].reshape(3, 3).T / n - np.outer(mu_q, mu_p)  # sum (q - mu_q)(p - mu_p)^T / n
    fit = similarity_from_moments(n, mu_p, mu_q, mom[17] / n - mu_p @ mu_p, cov)
    if bool(fit.degenerate):
        return None
    m = np.eye(4)
    m[:3, :3] = fit.rotation
    m[:3, 3] = mu_q - fit.rotation @ mu_p
    return m


def _plane_step(mom: np.ndarray) -> np.ndarray | None:
    if mom[18] < 6:
        return None
    x = np.linalg.lstsq(mom[19:55].reshape(6, 6), mom[55:61], rcond=None)[0]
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


def stride_subsample(points: np.ndarray, count: int) -> np.ndarray:
    """At most ``count`` of ``points (N, 3)``, evenly strided (all of them when ``N <= count``)."""
    if len(points) <= count:
        return points
    return points[np.linspace(0, len(points) - 1, count).astype(np.int64)]
