"""Robust similarity alignment of CCM points to the scene point map.

One entry point, :func:`estimate_similarity`, fits ``dst ~ s R src + t`` (``src`` canonical,
``dst`` camera) with one of three solvers:

- ``umeyama``: the closed-form weighted least-squares fit (Umeyama, "Least-squares estimation
  of transformation parameters between two point patterns", TPAMI 1991), reflection-safe;
- ``ransac``: the paper's procedure (Appendix "Robust Geometric Alignment"): subsample to
  ``N_max``, minimal samples of ``m`` pairs fitted in closed form, adaptive threshold
  ``delta = alpha ||max(P) - min(P)||`` over the points inside the far-outlier fences of
  :func:`within_fences`, early stop for a success probability up to a hard limit, then inlier
  refits (Fischler and Bolles, CACM 1981); the vectorised core is
  :mod:`mirascene.geometry.ransac`;
- ``irls``: iteratively reweighted least squares with Huber weights (Holland and Welsch 1977),
  the paper's alternative solver.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from mirascene.geometry.closed_form import SimilarityBatch, umeyama
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.points import (
    column_extent,
    column_mean,
    finite_rows,
    quantiles,
    row_norms,
    row_sqnorms,
)
from mirascene.geometry.ransac import ransac_iterations, run_ransac
from mirascene.geometry.types import FitStatus, ResidualStats, Sim3, SimilarityFit

Method = Literal["ransac", "umeyama", "irls"]
METHODS: tuple[str, ...] = ("ransac", "umeyama", "irls")


def estimate_similarity(
    src: np.ndarray,
    dst: np.ndarray,
    method: Method = "ransac",
    *,
    weights: np.ndarray | None = None,
    threshold: float | None = None,
    config: AlignConfig | None = None,
    seed: int | None = None,
) -> SimilarityFit:
    """Fit ``dst ~ s R src + t`` robustly: the pose of a CCM in the scene point map.

    Args:
        src: ``(N, 3)`` canonical points ``C_i``.
        dst: ``(N, 3)`` camera points ``P_i``.
        method: ``"ransac"`` (the paper's default), ``"umeyama"`` or ``"irls"``.
        weights: optional ``(N,)`` non-negative per-pair weights (zero drops a pair).
        threshold: absolute inlier threshold; default :func:`adaptive_threshold`,
            ``alpha ||max(P) - min(P)||`` over the camera points inside the fences.
        config: solver settings, default :class:`~mirascene.geometry.config.AlignConfig`.
        seed: RANSAC seed, default ``config.seed``.

    Returns:
        A :class:`~mirascene.geometry.types.SimilarityFit`. Pairs with NaN or inf never take part;
        pairs whose camera point lies outside the fences of :func:`within_fences` (far
        outliers, e.g. a depth pixel at 65 m or 1e19 in a 1 m object) take no part in the
        fit either, but count among the pairs scored (as outliers) in the fit's statistics.
        Too few usable pairs give status ``insufficient``, points that do not fix a rotation
        ``degenerate``; the transform is then the best finite estimate (or the identity).
        RANSAC draws samples until the early-stop bound for its best inlier ratio is met, at
        most ``config.max_iterations``; ``hit_iteration_cap`` says the limit cut it short.

    Raises:
        ValueError: shapes that are not ``(N, 3)`` alike, or invalid weights or method.
    """
    cfg = config or AlignConfig()
    src, dst = _as_points(src, "src"), _as_points(dst, "dst")
    if src.shape != dst.shape:
        raise ValueError(f"src and dst must have the same shape, got {src.shape} and {dst.shape}")
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    w = _as_weights(weights, len(src))
    usable = finite_rows(src) & finite_rows(dst)
    if w is not None:
        usable &= w > 0
    if threshold is not None:
        threshold = _as_threshold(threshold)

    def fail(status: FitStatus, delta: float = 0.0) -> SimilarityFit:
        return summarize_fit(Sim3.identity(), src, dst, usable, delta, 0, 0, status, method)

    fitted = usable.copy()
    fitted[usable] = within_fences(dst[usable])
    if int(fitted.sum()) < (cfg.sample_size if method == "ransac" else 3):
        return fail("insufficient")
    s_u, d_u = src[fitted], dst[fitted]
    w_u = None if w is None else w[fitted]
    delta = threshold if threshold is not None else _extent_threshold(d_u, cfg.alpha)
    # Every solver works in a normalised frame (centred, unit RMS): well scaled from 1e-150 to
    # 1e150, and float32 scoring in RANSAC keeps ample precision.
    frame = _Frame.of(s_u, d_u)
    if frame is None or not delta > 0:
        return fail("degenerate", delta)
    a, b, delta_n = frame.forward(s_u, d_u, delta)
    full = umeyama(a, b, w_u)
    if bool(full.degenerate):
        return fail("degenerate", delta)
    iters = refinements = 0
    capped = False
    if method == "umeyama":
        fit_n = _sim3(full)
    elif method == "irls":
        fit_n, iters = _irls(a, b, w_u, _sim3(full), delta_n, cfg)
    else:
        rng = np.random.default_rng(cfg.seed if seed is None else seed)
        run = run_ransac(a, b, w_u, delta_n, cfg, rng, _sim3(full))
        fit_n, iters, refinements, capped = run.transform, run.samples, run.refinements, run.capped
    transform = frame.back(fit_n)
    fit = summarize_fit(
        transform, src, dst, usable, delta, iters, refinements, "ok", method, capped=capped
    )
    if int(fit.inliers.sum()) < cfg.min_inliers:
        return dataclasses.replace(fit, status="insufficient")
    return fit


@dataclass(frozen=True)
class _Frame:
    """Centring and isotropic scaling of both point sets: ``a = (src - mu_s) / sc_s``,
    ``b = (dst - mu_d) / sc_d``; a fit ``b = s' R a + t'`` maps back to
    ``s = s' sc_d / sc_s``, ``t = sc_d t' + mu_d - s R mu_s``."""

    mu_s: np.ndarray
    mu_d: np.ndarray
    sc_s: float
    sc_d: float

    @staticmethod
    def of(src: np.ndarray, dst: np.ndarray) -> _Frame | None:
        """The frame of two point sets, or None when either is a single point."""
        mu_s, mu_d = column_mean(src), column_mean(dst)
        sc_s, sc_d = _rms_radius(src - mu_s), _rms_radius(dst - mu_d)
        if not (sc_s > 0 and sc_d > 0 and np.isfinite(sc_s * sc_d)):
            return None
        return _Frame(mu_s, mu_d, sc_s, sc_d)

    def forward(self, src, dst, delta: float) -> tuple[np.ndarray, np.ndarray, float]:
        return (src - self.mu_s) / self.sc_s, (dst - self.mu_d) / self.sc_d, delta / self.sc_d

    def back(self, t: Sim3) -> Sim3:
        s = t.scale * self.sc_d / self.sc_s
        return Sim3(
            s, t.rotation, self.sc_d * t.translation + self.mu_d - s * t.rotation @ self.mu_s
        )


def _rms_radius(centred: np.ndarray) -> float:
    """``sqrt(mean |x|^2)`` without overflow or underflow (scaled by the largest coordinate)."""
    lo, hi = column_extent(centred)
    m = float(max(np.abs(lo).max(), np.abs(hi).max()))
    return m * math.sqrt(float(row_sqnorms(centred / m).mean())) if m > 0 else 0.0


FENCE_QUANTILES = (0.05, 0.95)
"""Per-axis quantiles ``q_lo, q_hi`` of the camera points that bound their central 90%."""
FENCE_WIDTH = 1.0
"""``k``: the fences stand ``k`` robust diagonals outside the central box (see
:func:`within_fences`)."""


def within_fences(dst: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: the finite camera points ``P_i`` inside the far-outlier fences.

    With the per-axis quantiles ``q_lo = Q_0.05(P)``, ``q_hi = Q_0.95(P)`` and the robust
    diagonal ``r = ||q_hi - q_lo||_2``, a point is kept when, on every axis ``j``,
    ``q_lo_j - k r <= P_ij <= q_hi_j + k r`` (``k`` = :data:`FENCE_WIDTH` = 1). Up to 5% of
    the points on either side of each axis can be anywhere without moving the fences, and an
    object's own points (its central 90% plus one more diagonal on every side) are never cut,
    so on data without far outliers every point is kept and the threshold is the paper's. The
    fence is isotropic (``r``, not the axis's own range) so that a flat object is not cut
    along its thin axis. A set of fewer than 2 points keeps every finite point.
    """
    dst = np.asarray(dst, dtype=np.float64)
    keep = finite_rows(dst)
    pts = dst[keep]
    if len(pts) < 2:
        return keep
    q = np.stack([quantiles(np.ascontiguousarray(pts[:, j]), FENCE_QUANTILES) for j in range(3)])
    lo, hi = q[:, 0], q[:, 1]
    with np.errstate(over="ignore", invalid="ignore"):
        r = FENCE_WIDTH * float(np.linalg.norm(hi - lo))
        inside = ((pts >= lo - r) & (pts <= hi + r)).all(1)
    keep[keep] = inside
    return keep


def adaptive_threshold(dst: np.ndarray, alpha: float) -> float:
    """``delta = alpha ||max(P') - min(P')||_2``: the inlier threshold scaled by the diagonal
    of the bounding box of the camera points ``P'`` inside the fences of
    :func:`within_fences` (scale-invariant for non-metric depth). Equal to the paper's
    ``alpha ||max(P) - min(P)||`` when no point is a far outlier; a few far points (three
    depth pixels at 65 m, one at 1e19, in a 1 m object) leave it unchanged."""
    dst = np.asarray(dst, dtype=np.float64)
    return _extent_threshold(dst[within_fences(dst)], alpha)


def _extent_threshold(dst: np.ndarray, alpha: float) -> float:
    """``alpha ||max(P) - min(P)||_2`` of points already fenced."""
    if len(dst) == 0:
        return 0.0
    lo, hi = column_extent(dst)
    return float(alpha * np.linalg.norm(hi - lo))


def residuals(transform: Sim3, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """``(N,)`` Euclidean residuals ``||dst_i - (s R src_i + t)||``."""
    return row_norms(dst - transform.apply(src))


def _irls(src, dst, w, init: Sim3, delta: float, cfg: AlignConfig) -> tuple[Sim3, int]:
    """Huber IRLS: weights ``min(1, delta / r_i)`` times the user weights, refit until the
    Huber cost ``sum rho(r_i)`` changes by less than ``irls_tolerance`` (relative)."""
    base = np.ones(len(src)) if w is None else w
    transform, prev, rounds = init, math.inf, 0
    while rounds < cfg.irls_iterations:
        rounds += 1
        r = residuals(transform, src, dst)
        cost = float((base * np.where(r <= delta, 0.5 * r**2, delta * (r - 0.5 * delta))).sum())
        if abs(prev - cost) <= cfg.irls_tolerance * max(cost, 1e-300):
            break
        prev = cost
        fit = umeyama(src, dst, base * np.minimum(1.0, delta / np.maximum(r, 1e-300)))
        if bool(fit.degenerate):
            break
        transform = _sim3(fit)
    return transform, rounds


def _sim3(batch: SimilarityBatch) -> Sim3:
    return Sim3(float(batch.scale), np.asarray(batch.rotation), np.asarray(batch.translation))


def _as_weights(weights, n: int) -> np.ndarray | None:
    if weights is None:
        return None
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (n,):
        raise ValueError(f"weights must have shape ({n},), got {w.shape}")
    if not np.all(np.isfinite(w) & (w >= 0)):
        raise ValueError("weights must be finite and non-negative")
    return w


def _as_threshold(threshold) -> float:
    try:
        value = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(f"threshold must be a positive number, got {threshold!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"threshold must be a positive number, got {threshold!r}")
    return value


def _as_points(x: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got {arr.shape}")
    return arr


def summarize_fit(
    transform: Sim3,
    src: np.ndarray,
    dst: np.ndarray,
    usable: np.ndarray,
    delta: float,
    iterations: int,
    refinements: int,
    status: FitStatus,
    method: str,
    capped: bool = False,
) -> SimilarityFit:
    """Package a transform as a :class:`SimilarityFit`: inliers (``r < delta``) and residual
    statistics over the ``usable`` pairs (``(N,)`` bool); the others are never inliers.
    ``capped`` is the fit's ``hit_iteration_cap``."""
    r = np.full(len(src), np.inf)
    if usable.any():
        r[usable] = residuals(transform, src[usable], dst[usable])
    inliers = usable & (r < delta)
    ru = r[usable]
    if ru.size:
        median, p90 = quantiles(ru, (0.5, 0.9))
        stats = ResidualStats(
            mean=float(ru.mean()),
            median=float(median),
            p90=float(p90),
            max=float(ru.max()),
            inlier_rmse=float(np.sqrt(np.mean(r[inliers] ** 2))) if inliers.any() else 0.0,
        )
    else:
        stats = ResidualStats(0.0, 0.0, 0.0, 0.0, 0.0)
    ratio = float(inliers.sum() / ru.size) if ru.size else 0.0
    return SimilarityFit(
        transform,
        inliers,
        ratio,
        stats,
        float(delta),
        iterations,
        refinements,
        status,
        method,
        hit_iteration_cap=capped,
    )


__all__ = [
    "METHODS",
    "SimilarityBatch",
    "adaptive_threshold",
    "estimate_similarity",
    "ransac_iterations",
    "residuals",
    "summarize_fit",
    "umeyama",
    "within_fences",
]
