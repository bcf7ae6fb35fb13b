"""Metrics of the paper's protocol (Sec. 3.1; Appendix "Metric Definitions and Computation").

Pure functions on arrays, batched over leading dimensions where the docstring says so. Point
sets are ``(..., N, 3)``; boxes are ``(..., 2, 3)`` arrays of ``[min corner, max corner]``;
masks ``(..., H, W)`` bool. Distances are Euclidean. Which way is better:

========================  =======  ================================================
metric                    better   function
========================  =======  ================================================
CD (Chamfer)              lower    :func:`chamfer_distance`
FS@tau (F-score)          higher   :func:`f_score`
EMD                       lower    :func:`earth_movers_distance`
3D-IoU                    higher   :func:`aabb_iou`
ICP-Rot (degrees)         lower    :func:`icp_rotation_error`
2D-IoU                    higher   :func:`mask_iou`
ADD-S                     lower    :func:`add_s`
PSNR (dB)                 higher   :func:`psnr`
CD / F@0.01 / F@0.05      l / h    :func:`correspondence_score` (3D-2D correspondence)
========================  =======  ================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.distance import cdist

from mirascene.evaluate import grid as _grid
from mirascene.evaluate.grid import nearest
from mirascene.evaluate.icp import icp_point_to_point
from mirascene.geometry.points import column_extent, column_mean
from mirascene.geometry.transforms import rotation_angle
from mirascene.geometry.types import Sim3


def bounding_box(points: np.ndarray) -> np.ndarray:
    """Axis-aligned bounding box ``(..., 2, 3)`` of points ``(..., N, 3)``."""
    return np.stack(column_extent(np.asarray(points, dtype=np.float64)), axis=-2)


def aabb_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3D-IoU ``(...)`` of axis-aligned boxes ``(..., 2, 3)``:
    ``vol(A n B) / (vol(A) + vol(B) - vol(A n B))`` with
    ``vol(A n B) = prod_k max(0, min(A_max, B_max)_k - max(A_min, B_min)_k)``; 0 when both
    boxes are empty."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    inter = np.prod(
        np.clip(
            np.minimum(a[..., 1, :], b[..., 1, :]) - np.maximum(a[..., 0, :], b[..., 0, :]), 0, None
        ),
        axis=-1,
    )
    vol_a = np.prod(np.clip(a[..., 1, :] - a[..., 0, :], 0, None), axis=-1)
    vol_b = np.prod(np.clip(b[..., 1, :] - b[..., 0, :], 0, None), axis=-1)
    union = vol_a + vol_b - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


@dataclass(frozen=True)
class PoseError:
    """Errors of an estimated canonical-to-camera Sim(3) against the ground truth."""

    rotation_deg: float
    """Geodesic angle of ``R_gt^T R_est`` in degrees."""
    scale_rel: float
    """``|s_est / s_gt - 1|``."""
    translation: float
    """``||t_est - t_gt||`` in camera units."""
    translation_rel: float
    """Translation error over the diagonal of the ground-truth posed object's box."""
    box_iou: float
    """3D-IoU of the axis-aligned camera-frame boxes of the object posed both ways."""


def pose_error(estimate: Sim3, truth: Sim3, canonical_points: np.ndarray) -> PoseError:
    """Compare two poses of one object given by ``(N, 3)`` canonical points (e.g. its surface
    samples or box corners)."""
    box_gt = bounding_box(truth.apply(canonical_points))
    box_est = bounding_box(estimate.apply(canonical_points))
    trans = float(np.linalg.norm(estimate.translation - truth.translation))
    return PoseError(
        rotation_deg=float(np.degrees(rotation_angle(truth.rotation, estimate.rotation))),
        scale_rel=abs(estimate.scale / truth.scale - 1.0),
        translation=trans,
        translation_rel=trans / float(np.linalg.norm(box_gt[1] - box_gt[0])),
        box_iou=float(aabb_iou(box_gt, box_est)),
    )


@dataclass(frozen=True)
class NearestDistances:
    """Nearest-neighbour distances between point sets ``A (..., N, 3)`` and ``B (..., M, 3)``.

    The Chamfer distance, F-score and ADD-S are all functions of these two arrays.
    """

    forward: np.ndarray
    """``(..., N)``: ``d(a_i, B) = min_j ||a_i - b_j||``."""
    backward: np.ndarray
    """``(..., M)``: ``d(b_j, A)``."""

    def chamfer(self, squared: bool = True) -> np.ndarray:
        """``(...)``. ``squared`` (the protocol's form, as the release computes it):
        ``mean_i d(a_i, B)^2 + mean_j d(b_j, A)^2``; otherwise the plain L1 mean
        ``(mean_i d(a_i, B) + mean_j d(b_j, A)) / 2`` (CUPID's form, used for the 3D-2D
        correspondence table)."""
        if squared:
            return (self.forward**2).mean(-1) + (self.backward**2).mean(-1)
        return (self.forward.mean(-1) + self.backward.mean(-1)) / 2

    def f_score(self, threshold: float = 0.1) -> np.ndarray:
        """``(...)``: ``2 P R / (P + R)`` with precision ``P = mean_i [d(a_i, B) < tau]`` and
        recall ``R = mean_j [d(b_j, A) < tau]``; 0 when ``P + R = 0`` (Tatarchenko et al.,
        "What do single-view 3D reconstruction networks learn?", CVPR 2019)."""
        p = (self.forward < threshold).mean(-1)
        r = (self.backward < threshold).mean(-1)
        return np.where(p + r > 0, 2 * p * r / np.where(p + r > 0, p + r, 1.0), 0.0)


def nearest_distances(a: np.ndarray, b: np.ndarray) -> NearestDistances:
    """Both ways' nearest-neighbour distances of ``a (..., N, 3)`` and ``b (..., M, 3)`` (same
    leading dimensions), exact: on uniform grids (:func:`mirascene.evaluate.grid.nearest`; k-d trees
    without numba)."""
    lead, a2, b2 = _pairs(a, b)
    fwd = np.empty(a2.shape[:2])
    bwd = np.empty(b2.shape[:2])
    for i, (x, y) in enumerate(zip(a2, b2)):
        fwd[i] = nearest(x, y)
        bwd[i] = nearest(y, x)
    return NearestDistances(fwd.reshape(lead + fwd.shape[1:]), bwd.reshape(lead + bwd.shape[1:]))


def chamfer_distance(a: np.ndarray, b: np.ndarray, squared: bool = True) -> np.ndarray:
    """Chamfer distance ``(...)`` of point sets ``(..., N, 3)``, ``(..., M, 3)``:
    ``CD = mean_a min_b ||a - b||^2 + mean_b min_a ||a - b||^2`` (``squared``, the protocol),
    or ``(mean_a min_b ||a - b|| + mean_b min_a ||a - b||) / 2``; see
    :meth:`NearestDistances.chamfer`."""
    return nearest_distances(a, b).chamfer(squared)


def f_score(a: np.ndarray, b: np.ndarray, threshold: float = 0.1) -> np.ndarray:
    """F-score ``(...)`` at distance ``threshold`` of prediction ``a`` against target ``b``;
    see :meth:`NearestDistances.f_score`."""
    return nearest_distances(a, b).f_score(threshold)


def earth_movers_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Earth Mover's distance ``(...)`` of equal-size point sets ``(..., N, 3)``:
    ``EMD = min_{sigma in S_N} (1 / N) sum_i ||a_i - b_sigma(i)||`` (the optimal transport
    cost between the uniform distributions on the two sets, whose optimum is a permutation).
    With numba, by the epsilon-scaling auction of :func:`mirascene.evaluate.kernels.assignment`
    (within ``1e-12`` of the largest distance of the optimum: to rounding); without, by the
    exact Hungarian-type assignment of ``scipy.optimize.linear_sum_assignment`` (Crouse 2016),
    ~4x slower at the protocol's ``N = 1024``."""
    lead, a2, b2 = _pairs(a, b)
    if a2.shape[1] != b2.shape[1]:
        raise ValueError(f"EMD needs equal-size point sets, got {a2.shape[1]} and {b2.shape[1]}")
    out = np.empty(len(a2))
    for i, (x, y) in enumerate(zip(a2, b2)):
        cost = cdist(x, y)
        if _grid.have_numba() and np.isfinite(cost).all():
            cols = _grid.kernels().assignment(cost)
        else:
            cols = linear_sum_assignment(cost)[1]  # rows come sorted: 0 .. N - 1
        out[i] = cost[np.arange(len(cost)), cols].mean()
    return out.reshape(lead)


def diameter(points: np.ndarray) -> np.ndarray:
    """Diameter ``(...)`` of point sets ``(..., N, 3)``: ``max_{i, j} ||p_i - p_j||``.

    The maximum of a convex function over a set is reached on its convex hull's vertices, so it
    is searched among those (``scipy.spatial.ConvexHull``), falling back to all pairs (chunked)
    for flat or tiny sets. Of a mesh's vertices it is the diameter of its surface.
    """
    pts = np.asarray(points, dtype=np.float64)
    flat = pts.reshape(-1, *pts.shape[-2:])
    out = np.empty(len(flat))
    for i, x in enumerate(flat):
        try:
            x = x[ConvexHull(x).vertices]
        except (QhullError, ValueError):  # flat, collinear or fewer than 4 points
            pass
        chunks = (cdist(x[lo : lo + 2048], x).max() for lo in range(0, len(x), 2048))
        out[i] = max(chunks, default=0.0)
    return out.reshape(pts.shape[:-2])


def add_s(pred: np.ndarray, gt: np.ndarray, gt_diameter: np.ndarray | float | None = None):
    """ADD-S ``(...)`` of posed point sets ``pred (..., N, 3)``, ``gt (..., M, 3)``, the
    symmetric form of the paper (after SAM 3D; Xiang et al., PoseCNN, RSS 2018):
    ``ADD(A, B) = mean_{x in A} min_{y in B} ||x - y||`` and
    ``ADD-S = (ADD(M, M_gt) + ADD(M_gt, M)) / (2 d)``, ``d`` the diameter of ``M_gt``
    (computed by :func:`diameter` when not given)."""
    d = diameter(gt) if gt_diameter is None else np.asarray(gt_diameter, dtype=np.float64)
    nd = nearest_distances(pred, gt)
    return (nd.forward.mean(-1) + nd.backward.mean(-1)) / (2 * np.maximum(d, 1e-12))


@dataclass(frozen=True)
class IcpRotation:
    """Result of :func:`icp_rotation_error`."""

    degrees: float
    """Residual rotation angle in degrees; NaN when the fit is not valid."""
    fitness: float
    """Fraction of predicted points with a correspondence at the end of ICP."""
    valid: bool
    """``fitness > 1e-4`` (a failed ICP returns the identity, which must not read as 0 deg)."""


def icp_rotation_error(
    pred: np.ndarray,
    gt: np.ndarray,
    gt_diameter: float | None = None,
    max_distance: float = 0.1,
    iterations: int = 100,
) -> IcpRotation:
    """ICP-Rot of posed point sets ``pred (N, 3)`` and ``gt (M, 3)`` (the paper, after SAM 3D):
    both centred on their means and divided by the GT diameter ``d``,
    ``x' = (x - mean(X)) / d``, then a point-to-point ICP from the identity (correspondences
    within ``max_distance``, at most ``iterations``); the metric is the geodesic angle of its
    rotation, ``arccos((tr R - 1) / 2)``, in degrees."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    d = float(diameter(gt)) if gt_diameter is None else float(gt_diameter)
    d = max(d, 1e-12)
    res = icp_point_to_point(
        (pred - column_mean(pred)) / d, (gt - column_mean(gt)) / d, max_distance, None, iterations
    )
    valid = res.fitness > 1e-4
    angle = float(np.degrees(rotation_angle(np.eye(3), res.rotation))) if valid else np.nan
    return IcpRotation(angle, float(res.fitness), bool(valid))


def mask_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU ``(...)`` of boolean masks ``(..., H, W)``: ``|A n B| / |A u B|``; 0 when both are
    empty (as the release's evaluator)."""
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    inter = (a & b).sum((-2, -1))
    union = (a | b).sum((-2, -1))
    return np.where(union > 0, inter / np.maximum(union, 1), 0.0)


def psnr(
    pred: np.ndarray, target: np.ndarray, max_value: float = 1.0, mask: np.ndarray | None = None
) -> np.ndarray:
    """Peak signal-to-noise ratio ``(...)`` in dB of images ``(..., H, W, C)``:
    ``PSNR = 10 log10(max_value^2 / MSE)`` with the MSE over all pixels and channels (over the
    pixels of ``mask (..., H, W)`` only, when given); ``inf`` for identical images."""
    pred = np.asarray(pred, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    err = (pred - target) ** 2
    if mask is None:
        mse = err.mean((-3, -2, -1))
    else:
        w = np.broadcast_to(np.asarray(mask, dtype=np.float64)[..., None], err.shape)
        mse = (err * w).sum((-3, -2, -1)) / np.maximum(w.sum((-3, -2, -1)), 1)
    with np.errstate(divide="ignore"):
        return 10 * np.log10(max_value**2 / mse)


@dataclass(frozen=True)
class CorrespondenceScore:
    """3D-2D correspondence quality of one point set against a reference (CUPID's protocol)."""

    chamfer: float
    """L1-mean Chamfer distance ``(mean d(a, B) + mean d(b, A)) / 2``; NaN if a set is empty."""
    thresholds: tuple[float, ...]
    f_scores: tuple[float, ...]
    """F-score at each threshold (0 when a set is empty)."""
    points: int
    """Size of the evaluated point set."""

    def f_at(self, threshold: float) -> float:
        return self.f_scores[self.thresholds.index(threshold)]


def correspondence_score(
    points: np.ndarray, reference: np.ndarray, thresholds: tuple[float, ...] = (0.01, 0.05)
) -> CorrespondenceScore:
    """CD and F-scores of ``points (N, 3)`` against ``reference (M, 3)``, the metrics of the
    paper's Table 3 (the Mesh+GT, CCM+GT and CCM+Mesh settings differ only in which two point
    sets are compared; see :func:`mirascene.evaluate.protocol.evaluate_correspondence`)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    reference = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    thresholds = tuple(float(t) for t in thresholds)
    if len(points) == 0 or len(reference) == 0:
        return CorrespondenceScore(np.nan, thresholds, (0.0,) * len(thresholds), len(points))
    nd = nearest_distances(points, reference)
    scores = tuple(float(nd.f_score(t)) for t in thresholds)
    return CorrespondenceScore(float(nd.chamfer(squared=False)), thresholds, scores, len(points))


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on a triangle mesh and the normals of the faces they lie on."""

    points: np.ndarray
    """``(N, 3)``."""
    normals: np.ndarray
    """``(N, 3)`` unit face normals (0 on degenerate faces)."""


def sample_surface(
    vertices: np.ndarray, faces: np.ndarray, count: int, rng: np.random.Generator
) -> SurfaceSamples:
    """``count`` uniform samples of the surface of a mesh ``vertices (V, 3)``, ``faces (F, 3)``.

    Face ``f`` is drawn with probability ``A_f / sum A`` and the point
    ``(1 - sqrt(r1)) a + sqrt(r1) (1 - r2) b + sqrt(r1) r2 c`` with ``r1, r2 ~ U(0, 1)``
    (Osada et al., "Shape distributions", ACM TOG 2002, eq. 1). A mesh without area falls back
    to its vertices, drawn uniformly, with zero normals.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(v) == 0:
        raise ValueError("cannot sample a mesh without vertices")
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1)
    if not area.sum() > 0:
        return SurfaceSamples(v[rng.integers(0, len(v), count)], np.zeros((count, 3)))
    cdf = np.cumsum(area)
    face = np.minimum(np.searchsorted(cdf, rng.random(count) * cdf[-1], side="right"), len(f) - 1)
    r1, r2 = np.sqrt(rng.random(count))[:, None], rng.random(count)[:, None]
    t = tri[face]
    points = (1 - r1) * t[:, 0] + r1 * (1 - r2) * t[:, 1] + r1 * r2 * t[:, 2]
    normals = cross[face] / np.maximum(area[face], 1e-300)[:, None]
    return SurfaceSamples(points, normals)


def _pairs(a: np.ndarray, b: np.ndarray):
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim < 2 or b.ndim < 2 or a.shape[-1] != 3 or b.shape[-1] != 3:
        raise ValueError(f"expected point sets (..., N, 3), got {a.shape} and {b.shape}")
    if a.shape[:-2] != b.shape[:-2]:
        raise ValueError(f"point sets need the same leading dimensions: {a.shape}, {b.shape}")
    if a.shape[-2] == 0 or b.shape[-2] == 0:
        raise ValueError("point sets must not be empty")
    lead = a.shape[:-2]
    return lead, a.reshape(-1, *a.shape[-2:]), b.reshape(-1, *b.shape[-2:])


__all__ = [
    "CorrespondenceScore",
    "IcpRotation",
    "NearestDistances",
    "PoseError",
    "SurfaceSamples",
    "aabb_iou",
    "add_s",
    "bounding_box",
    "chamfer_distance",
    "correspondence_score",
    "diameter",
    "earth_movers_distance",
    "f_score",
    "icp_rotation_error",
    "mask_iou",
    "nearest_distances",
    "pose_error",
    "psnr",
    "sample_surface",
]
