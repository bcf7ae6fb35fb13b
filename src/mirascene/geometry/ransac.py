"""The RANSAC core of :func:`mirascene.geometry.estimate_similarity` (``method="ransac"``).

The paper's procedure (Appendix "Robust Geometric Alignment"; Fischler and Bolles, CACM 1981):
minimal samples of ``m`` pairs fitted in closed form, scored by their inliers (residual below
``delta``), the early stop ``N(w) = ceil(log(1 - p) / log(1 - w^m))`` for the best inlier ratio
``w`` so far, capped at ``AlignConfig.max_iterations``, then inlier refits.

Three devices keep a run to a few milliseconds while the bound is followed exactly:

- the run is the sequential procedure computed in two vectorised steps (``batch_size``
  samples, then all that the bound still asks for; samples drawn past the stop are discarded),
  see :func:`stop_in_batch`;
- samples whose pairwise distances admit no common scale hold an outlier and are never fitted
  (:func:`edge_consistent`, which never rejects an all-inlier sample);
- hypotheses are scored many at once: for ``A = sR`` the squared residual expands into
  ``|b|^2 + s^2 |a|^2 + |t|^2 + 2 (A^T t).a - 2 t.b - 2 b^T A a``, linear in 18 per-pair
  features, so scoring ``K`` hypotheses over ``N`` pairs is one ``(K, 18) x (18, N)`` product.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from mirascene.geometry.closed_form import SimilarityBatch, horn_similarity
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.points import row_sqnorms
from mirascene.geometry.types import Sim3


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


@dataclass(frozen=True)
class RansacRun:
    """Outcome of :func:`run_ransac`."""

    transform: Sim3
    """The refined transform, in the frame of the pairs given."""
    samples: int
    """Minimal samples drawn (fitted and scored, or rejected by the edge test)."""
    refinements: int
    """Inlier refit rounds run."""
    capped: bool
    """The run stopped at ``max_iterations`` while the bound asked for more samples."""


def run_ransac(
    a: np.ndarray,
    b: np.ndarray,
    w: np.ndarray | None,
    delta: float,
    cfg: AlignConfig,
    rng: np.random.Generator,
    fallback: Sim3,
) -> RansacRun:
    """RANSAC on finite pairs ``b (N, 3) ~ s R a (N, 3) + t`` (best in a normalised frame,
    points of unit scale), then up to ``cfg.refinements`` inlier refits, weighted by the
    optional ``w (N,)``. ``fallback`` is returned when no sample gives a usable hypothesis."""
    if len(a) > cfg.max_points:
        keep = np.sort(rng.choice(len(a), cfg.max_points, replace=False))
        a, b, w = a[keep], b[keep], None if w is None else w[keep]
    n, m, cap = len(a), cfg.sample_size, cfg.max_iterations
    feats64 = pair_features(a, b)
    feats = feats64.astype(np.float32)
    pairs = np.concatenate([a, b], axis=1).astype(np.float32)  # (n, 6)
    thr2 = np.float32(delta**2)
    best_count, best, drawn, needed, stop = 0, None, 0, float(cap), None
    while stop is None:
        k = int(min(cfg.batch_size, needed) if drawn == 0 else needed - drawn)
        picks = draw_samples(rng, n, k, m)  # (m, k)
        idx = np.flatnonzero(edge_consistent(np.take(pairs, picks, axis=0), delta))
        counts = np.full(idx.size, -1, dtype=np.int64)
        if idx.size:
            fitted = picks[:, idx].T  # (K', m), fitted in float64
            hyp = horn_similarity(a[fitted], b[fitted])
            counts = _count_inliers(_score_coefficients(hyp), feats, thr2)
            counts[hyp.degenerate] = -1
        step = stop_in_batch(idx, counts, k, drawn, best_count, needed, n, cfg)
        stop, needed, j = step.stop, step.needed, step.best
        if j is not None:
            best_count = int(counts[j])
            best = Sim3(float(hyp.scale[j]), hyp.rotation[j], hyp.translation[j])
        drawn += k
    capped = bool(stop >= cap and _bound(best_count, n, cfg, capped=False) > cap)
    if best is None:  # no sample gave a usable hypothesis: least squares on all
        return RansacRun(fallback, stop, 0, capped)
    refined = refine(best, feats64, w, delta, cfg.refinements)
    return RansacRun(refined.transform, stop, refined.rounds, capped)


@dataclass(frozen=True)
class Refined:
    """Outcome of :func:`refine`."""

    transform: Sim3
    rounds: int
    """Refits run."""


def refine(
    transform: Sim3,
    feats: np.ndarray,
    w: np.ndarray | None,
    delta: float,
    rounds: int,
) -> Refined:
    """Up to ``rounds`` least-squares refits of ``b ~ s R a + t`` on the inliers
    (``|b_i - T a_i| < delta``) of the current transform, weighted by the optional ``w (N,)``,
    stopped once a refit no longer adds inliers. ``feats (18, N)`` are the float64
    :func:`pair_features`: residuals are ``coefficients(T) @ feats`` and the moments of a fit
    ``feats @ weights``, one matrix-vector product each."""
    d2 = delta * delta
    inl = _coefficients(transform) @ feats < d2
    done = 0
    while done < rounds and inl.sum() >= 3:
        refit = fit_from_moments(feats @ (inl if w is None else w * inl))
        if refit is None:
            break
        transform, done = refit, done + 1
        grown = _coefficients(transform) @ feats < d2
        if grown.sum() <= inl.sum():
            break
        inl = grown
    return Refined(transform, done)


def fit_from_moments(moments: np.ndarray) -> Sim3 | None:
    """Weighted least-squares ``b ~ s R a + t`` from ``moments (18,) = feats @ weights`` of
    :func:`pair_features`: with ``W = sum w``, means ``mu_a, mu_b``, ``sigma^2 = sum w |a|^2 / W
    - |mu_a|^2`` and ``Sigma = sum w b a^T / W - mu_b mu_a^T``, Umeyama's closed form (1991,
    eqs. 40-42) as :func:`mirascene.geometry.closed_form.umeyama`; None where that function
    reports a degenerate set. Exact for points of unit scale about the origin (the normalised
    frame), where the centring by moments loses no precision."""
    total = moments[2]
    if not total > 0:
        return None
    mu_a, mu_b = moments[3:6] / total, moments[6:9] / total
    var = moments[1] / total - mu_a @ mu_a
    cov = moments[9:18].reshape(3, 3) / total - np.outer(mu_b, mu_a)
    if not (np.isfinite(cov).all() and np.isfinite(var) and var > 0):
        return None
    u, d, vt = np.linalg.svd(cov)
    sign = 1.0 if np.linalg.det(u @ vt) >= 0 else -1.0
    trace = d[0] + d[1] + sign * d[2]
    if not (d[1] > 1e-9 * d[0] and trace > 0):
        return None
    rot = (u * np.array([1.0, 1.0, sign])) @ vt
    scale = float(trace / var)
    return Sim3(scale, rot, mu_b - scale * (rot @ mu_a))


def stop_in_batch(
    positions: np.ndarray,
    counts: np.ndarray,
    k: int,
    drawn: int,
    best_count: int,
    needed: float,
    n: int,
    cfg: AlignConfig,
) -> BatchStop:
    """Where sequential RANSAC stops within a batch of ``k`` samples after ``drawn`` others.

    ``counts (K',)`` are the inlier counts of the samples fitted, at batch positions
    ``positions (K',)`` (increasing); the others count as no inliers. Sample ``i`` (counted
    from 1 over the run) is the last when ``i >= min(max_iterations, N(c_i / n))``, ``c_i``
    the best count among samples ``1..i`` (``best_count`` before the batch, whose bound is
    ``needed``). The bound is piecewise constant between the samples that raise the best count,
    so the run ends in the first piece that reaches its own bound.
    """
    if counts.size:
        run_max = np.maximum.accumulate(np.maximum(counts, best_count))
        rises = np.flatnonzero(run_max > np.concatenate([[best_count], run_max[:-1]]))
    else:
        run_max = rises = np.zeros(0, dtype=np.int64)
    starts = np.concatenate([[0], positions[rises]]).astype(np.int64)
    ends = np.concatenate([positions[rises], [k]]).astype(np.int64)
    bounds = [needed] + [_bound(int(run_max[r]), n, cfg) for r in rises]
    for piece in range(len(bounds)):
        last = max(int(starts[piece]), math.ceil(bounds[piece]) - drawn - 1)
        if last < ends[piece]:
            j = int(rises[piece - 1]) if piece else None
            return BatchStop(drawn + last + 1, j, bounds[piece])
    return BatchStop(None, int(rises[-1]) if rises.size else None, bounds[-1])


@dataclass(frozen=True)
class BatchStop:
    """Outcome of :func:`stop_in_batch`."""

    stop: int | None
    """Samples drawn over the run when it stops, None when the batch ends first."""
    best: int | None
    """Index into ``counts`` of the new best sample before the stop, None if unchanged."""
    needed: float
    """The bound in force at the stop, or at the end of the batch."""


def _bound(count: int, n: int, cfg: AlignConfig, capped: bool = True) -> float:
    """:func:`ransac_iterations` for the inlier ratio ``count / n``, at most
    ``max_iterations`` when ``capped``."""
    need = ransac_iterations(count / n, cfg.sample_size, cfg.success_probability)
    return min(float(cfg.max_iterations), need) if capped else need


def edge_consistent(sample: np.ndarray, delta: float) -> np.ndarray:
    """``(k,)`` bool: the ``sample (m, k, 6)`` pairs ``(a, b)`` admit one scale for all their
    pairwise distances.

    If pairs ``i, j`` are inliers of any similarity of scale ``s`` (residuals below ``delta``),
    ``| |b_i - b_j| - s |a_i - a_j| | < 2 delta``, so ``s`` lies in
    ``[(|b_ij| - 2 delta) / |a_ij|, (|b_ij| + 2 delta) / |a_ij|]``; a sample whose intervals
    do not intersect holds an outlier. The test never rejects an all-inlier sample, so the
    success bound stands (up to float32 rounding, covered by a slack of ``1e-5`` on
    ``2 delta`` for points of unit scale): it is the edge-length check of Open3D's RANSAC, made
    exact for an unknown scale. Pairs are tested in the stages of :func:`edge_stages`, the
    rejected samples dropped between stages.
    """
    k = sample.shape[1]
    tol = np.float32(2.0 * delta + 1e-5)
    keep, lo, hi = np.arange(k), None, None
    with np.errstate(divide="ignore", invalid="ignore"):
        for first, second in _stage_index(sample.shape[0]):
            d = sample[second] - sample[first]  # (pairs, k', 6)
            d *= d
            # squared lengths |a_ij|^2, |b_ij|^2 as (2, pairs * k'): one product with a
            # transposed view, contiguous rows
            sq = np.sqrt(_SUM_SQUARES @ d.reshape(-1, 6).T).reshape(2, *d.shape[:2])
            inv, db = np.reciprocal(sq[0]), sq[1]
            # fmax / fmin ignore NaN: a repeated pair (0 * inf) constrains nothing
            low = np.fmax.reduce((db - tol) * inv, axis=0)
            high = np.fmin.reduce((db + tol) * inv, axis=0)
            if lo is None:
                lo, hi = low, high
            else:
                np.fmax(lo, low, out=lo)
                np.fmin(hi, high, out=hi)
            ok = np.flatnonzero(lo <= hi)
            keep, lo, hi = keep[ok], lo[ok], hi[ok]
            sample = np.take(sample, ok, axis=1)  # twice as fast as sample[:, ok]
    out = np.zeros(k, dtype=bool)
    out[keep] = True
    return out


def edge_stages(m: int) -> list[list[tuple[int, int]]]:
    """Pairs of sample points in test order: ``(0, 1), (2, 3), ...``; then ``(1, 2), (3, 4),
    ...`` (and ``(m - 1, 0)`` for an even ``m``); then the other pairs, each of the
    ``m (m - 1) / 2`` once."""
    first = [(i, i + 1) for i in range(0, m - 1, 2)]
    cycle = [(i, (i + 1) % m) for i in range(1, m, 2)]
    seen = {frozenset(p) for p in first + cycle}
    rest = [(i, j) for j in range(m) for i in range(j) if frozenset((i, j)) not in seen]
    return [stage for stage in (first, cycle, rest) if stage]


_SUM_SQUARES = np.array([[1, 1, 1, 0, 0, 0], [0, 0, 0, 1, 1, 1]], dtype=np.float32)


@functools.cache
def _stage_index(m: int) -> list[tuple[slice | list[int], slice | list[int]]]:
    """:func:`edge_stages` as index pairs, a slice where the points are evenly spaced (a view,
    not a copy)."""

    def index(points: tuple[int, ...]) -> slice | list[int]:
        steps = {b - a for a, b in itertools.pairwise(points)}
        if len(steps) == 1 and (step := steps.pop()) > 0:
            return slice(points[0], points[-1] + 1, step)
        return list(points)

    return [tuple(index(ends) for ends in zip(*stage, strict=True)) for stage in edge_stages(m)]


def draw_samples(rng: np.random.Generator, n: int, k: int, m: int) -> np.ndarray:
    """``(m, k)`` indices into ``n`` pairs, one sample per column. Few pairs (``n <= 8 m``):
    distinct within each sample (a random partial permutation). Otherwise independent uniform
    draws, for which the bound's ``P(all m inliers) = w^m`` is exact; a repeated pair
    (probability below ``m^2 / 2n``) only leaves fewer distinct pairs to fit."""
    if n <= 8 * m:
        return np.argpartition(rng.random((k, n)), m - 1, axis=1)[:, :m].T
    return rng.integers(0, n, size=(m, k))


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


def pair_features(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(18, N)`` float64 features ``[|b|^2, |a|^2, 1, a, b, vec(b a^T)]`` of the pairs
    (``vec`` row-major: entry ``3 i + j`` is ``b_i a_j``)."""
    n = len(a)
    f = np.empty((18, n), dtype=np.float64)
    f[0] = row_sqnorms(b)
    f[1] = row_sqnorms(a)
    f[2] = 1.0
    f[3:6] = a.T
    f[6:9] = b.T
    f[9:18] = (b[:, :, None] * a[:, None, :]).reshape(n, 9).T
    return f


def _score_features(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`pair_features` in float32, for scoring."""
    return pair_features(a, b).astype(np.float32)


def _coefficients(t: Sim3) -> np.ndarray:
    """``(18,)`` float64 coefficients of one transform: ``c @ pair_features`` are the squared
    residuals ``|b - (s R a + t)|^2``."""
    one = np.array([t.scale]), t.rotation[None], t.translation[None], np.zeros(1, bool)
    batch = SimilarityBatch(*one)
    return _score_coefficients(batch, np.float64)[0]


def _score_coefficients(h: SimilarityBatch, dtype=np.float32) -> np.ndarray:
    """``(K, 18)`` coefficients (float32 by default): ``coeff @ features`` are the squared
    residuals."""
    k = h.scale.shape[0]
    big_a = h.scale[:, None, None] * h.rotation  # (K, 3, 3) = s R
    c = np.empty((k, 18), dtype=np.float64)
    c[:, 0] = 1.0
    c[:, 1] = h.scale**2
    c[:, 2] = (h.translation**2).sum(1)
    c[:, 3:6] = 2.0 * (np.swapaxes(big_a, 1, 2) @ h.translation[:, :, None])[:, :, 0]
    c[:, 6:9] = -2.0 * h.translation
    c[:, 9:18] = -2.0 * big_a.reshape(k, 9)
    return c.astype(dtype, copy=False)


__all__ = [
    "BatchStop",
    "RansacRun",
    "Refined",
    "draw_samples",
    "edge_consistent",
    "edge_stages",
    "fit_from_moments",
    "pair_features",
    "ransac_iterations",
    "refine",
    "run_ransac",
    "stop_in_batch",
]
