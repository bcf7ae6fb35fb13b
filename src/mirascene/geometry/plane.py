"""Planes: the closed-form least-squares fit and a robust (RANSAC) fit of a supporting plane.

A plane is ``{x : n . x + d = 0}`` with a unit normal ``n (3,)`` and an offset ``d``. Every plane
returned here is oriented towards the camera origin: the origin lies on its positive side,
``n . 0 + d = d >= 0``, so the signed distance ``n . x + d`` is positive on the camera's side
(for a floor seen from above: above the floor).

The least-squares plane of points ``x_i`` (weights ``w_i``) passes through their weighted
centroid ``c`` with ``n`` the eigenvector of the smallest eigenvalue of the weighted scatter
``S = sum_i w_i (x_i - c)(x_i - c)^T``; it minimises ``sum_i w_i (n . x_i + d)^2`` exactly.
The robust fit draws minimal samples of three points (``n ~ (b - a) x (c - a)``), keeps the one
with most points within ``threshold`` (early stop ``ceil(log(1 - p) / log(1 - w^3))``), then refits
the least-squares plane on its inliers a few times.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from mirascene.geometry.ransac import ransac_iterations

PlaneStatus = Literal["ok", "insufficient", "degenerate"]
"""Outcome of a plane fit: ``ok``; ``insufficient`` (fewer than three finite points or inliers);
``degenerate`` (the inliers are (nearly) collinear, so they fix no plane)."""

_DEGENERATE = 1e-9
"""A point set whose middle scatter eigenvalue is below this fraction of the largest is
collinear (the plane's normal is not determined)."""


@dataclass(frozen=True, eq=False)
class PlaneFit:
    """A fitted plane ``normal . x + offset = 0``, oriented so that ``offset >= 0`` (the camera
    origin on its positive side).

    Attributes:
        normal: ``(3,)`` unit normal.
        offset: ``d`` in ``n . x + d = 0``; the origin's distance to the plane.
        inliers: ``(N,)`` bool, the points (of the input, in order) within ``threshold``.
        status: see :data:`PlaneStatus`.
        threshold: inlier distance used (``inf`` for a least-squares fit of all points).
        rms: root mean square distance of the inliers to the plane.
        samples: minimal samples drawn (0 for a least-squares fit).
    """

    normal: np.ndarray
    offset: float
    inliers: np.ndarray
    status: PlaneStatus
    threshold: float
    rms: float
    samples: int = 0

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """``n . x + d`` of ``(..., 3)`` points: positive on the camera's side."""
        return np.asarray(points, dtype=np.float64) @ self.normal + self.offset

    def project(self, points: np.ndarray) -> np.ndarray:
        """The ``(..., 3)`` orthogonal projections ``x - (n . x + d) n`` onto the plane."""
        p = np.asarray(points, dtype=np.float64)
        return p - self.signed_distance(p)[..., None] * self.normal

    @property
    def ok(self) -> bool:
        """Whether the fit succeeded (``status == "ok"``)."""
        return self.status == "ok"


def least_squares_plane(points: np.ndarray, weights: np.ndarray | None = None) -> PlaneFit:
    """The plane minimising ``sum_i w_i (n . x_i + d)^2`` over ``(N, 3)`` points (non-finite rows
    ignored); ``inliers`` marks the points used. ``insufficient`` below three points,
    ``degenerate`` when they are collinear."""
    p = _as_points(points)
    ok = np.isfinite(p).all(axis=1)
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(p),):
        raise ValueError(f"plane weights must have shape ({len(p)},), got {w.shape}")
    ok &= np.isfinite(w) & (w > 0)
    if ok.sum() < 3:
        return _failed(len(p), "insufficient", np.inf)
    normal, offset, degenerate = _weighted_plane(p[ok], w[ok])
    if degenerate:
        return _failed(len(p), "degenerate", np.inf)
    dist = p[ok] @ normal + offset
    return PlaneFit(normal, offset, ok, "ok", np.inf, float(np.sqrt(np.mean(dist**2))))


def fit_plane(
    points: np.ndarray,
    threshold: float,
    *,
    iterations: int = 1000,
    seed: int = 0,
    success: float = 0.99,
    refinements: int = 3,
    max_score_points: int = 4000,
    batch_size: int = 64,
) -> PlaneFit:
    """Robust plane of ``(N, 3)`` points: RANSAC over three-point samples, inliers at
    ``|n . x + d| < threshold``, then ``refinements`` least-squares refits on the inliers.

    Hypotheses are scored on at most ``max_score_points`` points drawn uniformly (the final
    inliers are over all points). Sampling stops at the bound ``ceil(log(1 - p) / log(1 -
    w^3))`` of the best inlier ratio ``w`` so far, or at ``iterations`` samples. Non-finite rows
    are never inliers. Deterministic for a given ``seed``."""
    p = _as_points(points)
    if not (np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"plane threshold must be a positive number, got {threshold}")
    if iterations < 1:
        raise ValueError(f"plane iterations must be >= 1, got {iterations}")
    finite = np.flatnonzero(np.isfinite(p).all(axis=1))
    if len(finite) < 3:
        return _failed(len(p), "insufficient", threshold)
    rng = np.random.default_rng(seed)
    score = finite
    if len(score) > max_score_points:
        score = np.sort(rng.choice(finite, max_score_points, replace=False))
    q = p[score]
    best, best_count, drawn, need = None, -1, 0, float(iterations)
    while drawn < min(need, iterations):
        k = int(min(batch_size, iterations - drawn))
        hyp = _hypotheses(q, rng, k)  # (k, 4) rows [n, d], zero rows for degenerate samples
        drawn += k
        counts = (np.abs(q @ hyp[:, :3].T + hyp[:, 3]) < threshold).sum(axis=0)
        counts[~hyp.any(axis=1)] = -1
        i = int(np.argmax(counts))
        if counts[i] > best_count:
            best, best_count = hyp[i], int(counts[i])
            need = ransac_iterations(best_count / len(q), 3, success)
    if best is None or best_count < 3:
        return _failed(len(p), "insufficient", threshold, drawn)
    normal, offset = best[:3], float(best[3])
    inliers = np.zeros(len(p), dtype=bool)
    for _ in range(refinements + 1):
        dist = np.full(len(p), np.inf)
        dist[finite] = np.abs(p[finite] @ normal + offset)
        new = dist < threshold
        if new.sum() < 3:
            break
        inliers = new
        normal, offset, degenerate = _weighted_plane(p[inliers], np.ones(int(inliers.sum())))
        if degenerate:
            return _failed(len(p), "degenerate", threshold, drawn)
    if inliers.sum() < 3:
        return _failed(len(p), "insufficient", threshold, drawn)
    dist = np.full(len(p), np.inf)
    dist[finite] = np.abs(p[finite] @ normal + offset)
    inliers = dist < threshold
    rms = float(np.sqrt(np.mean(dist[inliers] ** 2))) if inliers.any() else np.inf
    return PlaneFit(normal, offset, inliers, "ok", float(threshold), rms, drawn)


def plane_from_normal_point(normal: np.ndarray, point: np.ndarray) -> PlaneFit:
    """The plane through ``point (3,)`` with normal direction ``normal (3,)`` (normalised and
    oriented towards the origin), as a :class:`PlaneFit` with no points (``inliers`` empty)."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    d = -float(n @ np.asarray(point, dtype=np.float64))
    if d < 0:
        n, d = -n, -d
    return PlaneFit(n, d, np.zeros(0, dtype=bool), "ok", np.inf, 0.0)


def _hypotheses(q: np.ndarray, rng: np.random.Generator, k: int) -> np.ndarray:
    """``(k, 4)`` planes ``[n, d]`` through ``k`` random triples of ``q (M, 3)`` (``n`` unit,
    oriented with ``d >= 0``); a row of zeros where the triple is (nearly) collinear."""
    idx = rng.integers(0, len(q), size=(k, 3))  # a repeated index is a collinear triple
    a, b, c = q[idx[:, 0]], q[idx[:, 1]], q[idx[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    scale = np.maximum(np.linalg.norm(b - a, axis=1) * np.linalg.norm(c - a, axis=1), 1e-300)
    good = norm > 1e-6 * scale
    n = np.where(good[:, None], n / np.where(good, norm, 1.0)[:, None], 0.0)
    d = -np.einsum("ij,ij->i", n, a)
    flip = np.where(d < 0, -1.0, 1.0)
    return np.concatenate([n * flip[:, None], (d * flip)[:, None]], axis=1)


def _weighted_plane(p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, float, bool]:
    """Least-squares ``(n, d, degenerate)`` of finite ``(M, 3)`` points with weights ``(M,)``."""
    c = (w[:, None] * p).sum(axis=0) / w.sum()
    x = p - c
    scatter = (w[:, None] * x).T @ x
    vals, vecs = np.linalg.eigh(scatter)  # ascending eigenvalues
    degenerate = not vals[2] > 0 or vals[1] < _DEGENERATE * vals[2]
    n = vecs[:, 0] / np.linalg.norm(vecs[:, 0])
    d = -float(n @ c)
    if d < 0:
        n, d = -n, -d
    return n, d, degenerate


def _failed(n: int, status: PlaneStatus, threshold: float, samples: int = 0) -> PlaneFit:
    """A failed fit: normal ``+Y`` (the camera's up), offset 0, no inliers."""
    return PlaneFit(
        np.array([0.0, 1.0, 0.0]), 0.0, np.zeros(n, dtype=bool), status, threshold, np.inf, samples
    )


def _as_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"plane fit needs (N, 3) points, got shape {p.shape}")
    return p
