"""Robust similarity alignment of CCM points to the scene point map.

One entry point, :func:`estimate_similarity`, fits ``dst ~ s R src + t`` (``src`` canonical,
``dst`` camera) with one of three solvers:

- ``umeyama``: the closed-form weighted least-squares fit (Umeyama, "Least-squares estimation
  of transformation parameters between two point patterns", TPAMI 1991), reflection-safe;
- ``ransac``: the paper's procedure (Appendix "Robust Geometric Alignment"): subsample to
  ``N_max``, minimal samples of ``m`` pairs fitted by Umeyama, adaptive threshold
  ``delta = alpha ||max(P) - min(P)||``, early stop for a success probability, then inlier refits
  (Fischler and Bolles, CACM 1981);
- ``irls``: iteratively reweighted least squares with Huber weights (Holland and Welsch 1977),
  the paper's alternative solver.

Hypotheses are scored many at once: for ``A = sR``, the squared residual expands into
``|b|^2 + s^2 |a|^2 + |t|^2 + 2 (A^T t).a - 2 t.b - 2 b^T A a``, linear in 18 per-pair features,
so scoring ``K`` hypotheses over ``N`` pairs is one ``(K, 18) x (18, N)`` matrix product; the
hypotheses themselves come from the batched closed form of
:func:`mirascene.geometry.closed_form.horn_similarity`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from mirascene.config import AlignConfig
from mirascene.geometry.closed_form import SimilarityBatch, horn_similarity, umeyama
from mirascene.geometry.points import (
    column_extent,
    column_mean,
    finite_rows,
    quantiles,
    row_norms,
    row_sqnorms,
)
from mirascene.types import FitStatus, ResidualStats, Sim3, SimilarityFit

Method = Literal["ransac", "umeyama", "irls"]
METHODS: tuple[str, ...] = ("ransac", "umeyama", "irls")


def ransac_iterations(inlier_ratio: float, sample_size: int, success: float) -> float:
    """Hypotheses needed to draw one all-inlier sample with probability ``success``:
    ``ceil(log(1 - p) / log(1 - w^m))`` (Fischler and Bolles 1981); ``inf`` when ``w = 0``."""
    wm = inlier_ratio**sample_size
    if wm >= 1.0:
        return 1.0
    if wm <= 0.0:
        return math.inf
    denom = math.log1p(-wm)
    return math.inf if denom == 0.0 else math.ceil(math.log(1.0 - success) / denom)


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
        threshold: absolute inlier threshold; default ``alpha ||max(P) - min(P)||``.
        config: solver settings, default :class:`~mirascene.config.AlignConfig`.
        seed: RANSAC seed, default ``config.seed``.

    Returns:
        A :class:`~mirascene.types.SimilarityFit`. Pairs with NaN or inf never take part.
        Too few usable pairs give status ``insufficient``, points that do not fix a rotation
        ``degenerate``; the transform is then the best finite estimate (or the identity).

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

    if int(usable.sum()) < (cfg.sample_size if method == "ransac" else 3):
        return fail("insufficient")
    s_u, d_u = src[usable], dst[usable]
    w_u = None if w is None else w[usable]
    delta = threshold if threshold is not None else adaptive_threshold(d_u, cfg.alpha)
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
    if method == "umeyama":
        fit_n = _sim3(full)
    elif method == "irls":
        fit_n, iters = _irls(a, b, w_u, _sim3(full), delta_n, cfg)
    else:
        rng = np.random.default_rng(cfg.seed if seed is None else seed)
        fit_n, iters, refinements = _ransac(a, b, w_u, delta_n, cfg, rng, _sim3(full))
    transform = frame.back(fit_n)
    fit = summarize_fit(transform, src, dst, usable, delta, iters, refinements, "ok", method)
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


def adaptive_threshold(dst: np.ndarray, alpha: float) -> float:
    """``delta = alpha ||max(P) - min(P)||_2``: the inlier threshold scaled by the diagonal of
    the camera points' bounding box (scale-invariant for non-metric depth)."""
    lo, hi = column_extent(dst)
    return float(alpha * np.linalg.norm(hi - lo))


def residuals(transform: Sim3, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """``(N,)`` Euclidean residuals ``||dst_i - (s R src_i + t)||``."""
    return row_norms(dst - transform.apply(src))


def _ransac(
    a: np.ndarray,
    b: np.ndarray,
    w: np.ndarray | None,
    delta: float,
    cfg: AlignConfig,
    rng: np.random.Generator,
    fallback: Sim3,
) -> tuple[Sim3, int, int]:
    """RANSAC on normalised finite pairs ``b ~ s R a + t``; returns the refined transform,
    the hypotheses scored and the refit rounds run. ``w`` weighs the refits only."""
    if len(a) > cfg.max_points:
        keep = np.sort(rng.choice(len(a), cfg.max_points, replace=False))
        a, b, w = a[keep], b[keep], None if w is None else w[keep]
    n = len(a)
    feats = _score_features(a, b)
    thr2 = np.float32(delta**2)
    best_count, best = -1, None
    scored, needed = 0, float(cfg.max_iterations)
    while scored < needed:
        # A first small batch, then all the early stop still asks for in one vectorised step.
        k = int(min(cfg.batch_size, needed) if scored == 0 else needed - scored)
        picks = _draw_samples(rng, n, k, cfg.sample_size)
        hyp = horn_similarity(a[picks], b[picks])
        counts = _count_inliers(_score_coefficients(hyp), feats, thr2)
        counts[hyp.degenerate] = -1
        j = int(np.argmax(counts))
        scored += k
        if counts[j] > best_count:
            best_count = int(counts[j])
            best = Sim3(float(hyp.scale[j]), hyp.rotation[j], hyp.translation[j])
            needed = min(
                float(cfg.max_iterations),
                ransac_iterations(best_count / n, cfg.sample_size, cfg.success_probability),
            )
    if best is None or best_count <= 0:
        return fallback, scored, 0  # no sample gave a usable hypothesis: least squares on all
    transform = best
    inl = residuals(transform, a, b) < delta
    rounds = 0
    while rounds < cfg.refinements and inl.sum() >= 3:
        refit = umeyama(a[inl], b[inl], None if w is None else w[inl])
        if bool(refit.degenerate):
            break
        transform, rounds = _sim3(refit), rounds + 1
        grown = residuals(transform, a, b) < delta
        if grown.sum() <= inl.sum():
            break
        inl = grown
    return transform, scored, rounds


def _draw_samples(rng: np.random.Generator, n: int, k: int, m: int) -> np.ndarray:
    """``(k, m)`` indices into ``n`` pairs, distinct within each row (sampling without
    replacement, as the early-stop bound assumes)."""
    if n <= 8 * m:  # few pairs: a random partial permutation per row
        return np.argpartition(rng.random((k, n)), m - 1, axis=1)[:, :m]
    picks = rng.integers(0, n, size=(k, m))
    while True:
        srt = np.sort(picks, axis=1)
        bad = np.flatnonzero((srt[:, 1:] == srt[:, :-1]).any(1))
        if bad.size == 0:
            return picks
        picks[bad] = rng.integers(0, n, size=(bad.size, m))


def _count_inliers(
    coeff: np.ndarray, feats: np.ndarray, thr2: np.float32, chunk: int = 64
) -> np.ndarray:
    """``(K,)`` number of pairs with squared residual below ``thr2`` for each hypothesis, in
    blocks of ``chunk`` hypotheses so that the residual block stays in cache."""
    k, n = coeff.shape[0], feats.shape[1]
    block = np.empty((min(chunk, k), n), dtype=np.float32)
    inside = np.empty(block.shape, dtype=bool)
    counts = np.empty(k, dtype=np.int64)
    acc = np.uint16 if n < 2**16 else np.int64  # narrow accumulator: several times faster
    for i in range(0, k, chunk):
        rows = slice(i, min(i + chunk, k))
        m = rows.stop - rows.start
        np.matmul(coeff[rows], feats, out=block[:m])
        np.less(block[:m], thr2, out=inside[:m])
        counts[rows] = inside[:m].view(np.uint8).sum(1, dtype=acc)
    return counts


def _score_features(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(18, N)`` float32 features ``[|b|^2, |a|^2, 1, a, b, vec(b a^T)]`` of the pairs."""
    n = len(a)
    f = np.empty((18, n), dtype=np.float64)
    f[0] = row_sqnorms(b)
    f[1] = row_sqnorms(a)
    f[2] = 1.0
    f[3:6] = a.T
    f[6:9] = b.T
    f[9:18] = (b[:, :, None] * a[:, None, :]).reshape(n, 9).T
    return f.astype(np.float32)


def _score_coefficients(h: SimilarityBatch) -> np.ndarray:
    """``(K, 18)`` float32 coefficients: ``coeff @ features`` are the squared residuals."""
    k = h.scale.shape[0]
    big_a = h.scale[:, None, None] * h.rotation  # (K, 3, 3) = s R
    c = np.empty((k, 18), dtype=np.float64)
    c[:, 0] = 1.0
    c[:, 1] = h.scale**2
    c[:, 2] = (h.translation**2).sum(1)
    c[:, 3:6] = 2.0 * (np.swapaxes(big_a, 1, 2) @ h.translation[:, :, None])[:, :, 0]
    c[:, 6:9] = -2.0 * h.translation
    c[:, 9:18] = -2.0 * big_a.reshape(k, 9)
    return c.astype(np.float32)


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
) -> SimilarityFit:
    """Package a transform as a :class:`SimilarityFit`: inliers (``r < delta``) and residual
    statistics over the ``usable`` pairs (``(N,)`` bool); the others are never inliers."""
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
        transform, inliers, ratio, stats, float(delta), iterations, refinements, status, method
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
]
