"""RANSAC's early stop and hard limit: the success bound, the sequential stop, the edge test.

References: the closed form ``1 - (1 - w^m)^N`` for the chance of drawing an all-inlier sample
in ``N`` tries, a plain Python loop for the sequential stop, and a per-sample float64 loop for
the pairwise-distance (edge) test.
"""

import math

import numpy as np
import pytest

from mirascene.demos.synthetic import synthesize_correspondences
from mirascene.geometry import estimate_similarity, ransac_iterations
from mirascene.geometry.closed_form import umeyama
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.ransac import (
    edge_consistent,
    edge_stages,
    fit_from_moments,
    pair_features,
    stop_in_batch,
)
from mirascene.geometry.transforms import random_rotation, rotation_angle

M, P = 6, 0.99


def success_chance(w: float, draws: float) -> float:
    """``1 - (1 - w^m)^N``: at least one all-inlier sample among ``N`` independent draws."""
    return 1.0 - (1.0 - w**M) ** draws


def solve_trials(trials: int, config: AlignConfig | None = None):
    """Fits at 30% inliers (70% planted outliers, exact inliers), one seed per trial, with the
    inlier ratio of the true pose at the fit's threshold (what an exact hypothesis scores)."""
    rows = []
    for seed in range(trials):
        case = synthesize_correspondences(np.random.default_rng(1000 + seed), 3000, 0.7, 0.0)
        fit = estimate_similarity(case.src, case.dst, config=config, seed=seed)
        ok = rotation_angle(fit.rotation, case.pose.rotation) < np.deg2rad(0.5)
        ok &= abs(fit.scale / case.pose.scale - 1) < 0.01
        r = np.linalg.norm(case.dst - case.pose.apply(case.src), axis=1)
        rows.append((bool(ok), fit, float(np.mean(r < fit.threshold))))
    return rows


def test_the_bound_needs_more_than_the_former_cap_at_30_percent():
    need = ransac_iterations(0.3, M, P)
    assert need == math.ceil(math.log(1 - P) / math.log(1 - 0.3**M)) == 6315
    assert success_chance(0.3, 1000) == pytest.approx(0.518, abs=1e-3)  # the former cap
    assert need <= AlignConfig().max_iterations  # the hard limit leaves the bound in charge


def test_success_rate_at_30_percent_inliers_meets_the_bound():
    rows = solve_trials(100)
    rate = np.mean([ok for ok, _, _ in rows])
    expected = min(success_chance(w, ransac_iterations(w, M, P)) for _, _, w in rows)
    assert expected >= P
    assert rate >= 0.95  # P(rate < 0.95 | p = 0.99) < 1e-3 over 100 trials
    cap, n = AlignConfig().max_iterations, 3000
    follows = 0
    for _, fit, w in rows:
        # Sequential stop: sample i ends the run once i >= N(best ratio so far). An exact
        # all-inlier sample scores as the true pose does; a slightly perturbed one keeps every
        # exact inlier and may gain a few planted outliers near the threshold (5 allowed).
        assert fit.iterations <= cap
        if not fit.hit_iteration_cap:
            assert fit.iterations >= ransac_iterations(w + 5 / n, M, P)
            follows += fit.iterations <= ransac_iterations(w, M, P)
    assert follows >= 0.9 * len(rows)  # the all-inlier sample came within the bound


def test_the_flag_reports_runs_cut_short_by_the_hard_limit():
    rows = solve_trials(30, AlignConfig(max_iterations=1000))
    for _, fit, w in rows:
        assert ransac_iterations(w, M, P) > 1000
        assert fit.iterations == 1000 and fit.hit_iteration_cap
    clean = synthesize_correspondences(np.random.default_rng(3), 2000, 0.2, 0.0)
    fit = estimate_similarity(clean.src, clean.dst, config=AlignConfig(max_iterations=1000))
    assert fit.iterations == ransac_iterations(fit.inlier_ratio, M, P) < 1000
    assert not fit.hit_iteration_cap
    for method in ("umeyama", "irls"):
        assert not estimate_similarity(clean.src, clean.dst, method).hit_iteration_cap


def sequential_stop(positions, counts, k, drawn, best, needed, n, cfg):
    """Reference: one sample at a time."""
    by_pos = dict(zip(positions.tolist(), range(len(counts)), strict=True))
    j = None
    for q in range(k):
        if q in by_pos and counts[by_pos[q]] > best:
            best, j = int(counts[by_pos[q]]), by_pos[q]
            need = ransac_iterations(best / n, cfg.sample_size, cfg.success_probability)
            needed = min(float(cfg.max_iterations), need)
        if drawn + q + 1 >= needed:
            return drawn + q + 1, j, needed
    return None, j, needed


@pytest.mark.parametrize("seed", range(40))
def test_batched_stop_equals_the_sequential_loop(seed):
    rng = np.random.default_rng(seed)
    cfg = AlignConfig(max_iterations=int(rng.integers(50, 3000)))
    n, k, drawn = 500, int(rng.integers(1, 2000)), int(rng.integers(0, 200))
    best = int(rng.integers(0, 200))
    needed = float(rng.integers(drawn + 1, cfg.max_iterations + 2))
    positions = np.sort(rng.choice(k, int(rng.integers(0, min(k, 60) + 1)), replace=False))
    counts = rng.integers(-1, 480, positions.size)
    got = stop_in_batch(positions, counts, k, drawn, best, min(needed, cfg.max_iterations), n, cfg)
    want = sequential_stop(
        positions, counts, k, drawn, best, min(needed, cfg.max_iterations), n, cfg
    )
    assert (got.stop, got.best, got.needed) == want


def edge_reference(sample: np.ndarray, delta: float) -> np.ndarray:
    """Per sample, in float64: do all pairwise scale intervals intersect?"""
    out = []
    for c in range(sample.shape[1]):
        pts = sample[:, c].astype(np.float64)  # (m, 6)
        lo, hi = -math.inf, math.inf
        for i in range(len(pts)):
            for j in range(i):
                da = float(np.linalg.norm(pts[i, :3] - pts[j, :3]))
                db = float(np.linalg.norm(pts[i, 3:] - pts[j, 3:]))
                if da > 0:
                    lo, hi = max(lo, (db - 2 * delta) / da), min(hi, (db + 2 * delta) / da)
                elif db > 2 * delta:  # a repeated source point with distinct targets
                    lo = math.inf
        out.append(lo <= hi)
    return np.array(out)


def samples_of(a, b, picks):
    """``(m, k, 6)`` float32 samples, as the RANSAC loop gathers them."""
    return np.concatenate([a, b], 1).astype(np.float32)[picks]


def test_edge_test_never_rejects_an_all_inlier_sample():
    rng = np.random.default_rng(7)
    delta = 0.05
    for scale in (0.2, 1.0, 3.0):
        a = rng.uniform(-1, 1, (4000, 3))
        noise = rng.standard_normal((4000, 3))
        noise *= (
            0.999
            * delta
            * rng.random((4000, 1)) ** (1 / 3)
            / np.linalg.norm(noise, axis=1)[:, None]
        )
        b = scale * a @ random_rotation(rng).T + rng.standard_normal(3) + noise  # |e| < delta
        picks = rng.integers(0, 4000, (M, 20000))
        assert edge_consistent(samples_of(a, b, picks), delta).all()


def test_edge_test_equals_the_reference_and_rejects_outliers():
    rng = np.random.default_rng(8)
    a = rng.uniform(-1, 1, (300, 3))
    b = 1.7 * a @ random_rotation(rng).T + 0.01 * rng.standard_normal((300, 3))
    out = rng.random(300) < 0.5
    b[out] = rng.uniform(-2, 2, (int(out.sum()), 3))
    picks = rng.integers(0, 300, (M, 3000))
    sample = samples_of(a, b, picks)
    got, want = edge_consistent(sample, 0.03), edge_reference(sample, 0.03)
    assert np.mean(got == want) > 0.999  # float32 rounding at the boundary only
    clean = ~out[picks].any(0)
    assert got[clean].all()
    assert np.mean(got[~clean]) < 0.1  # samples holding an outlier are mostly never fitted
    stages = edge_stages(M)
    flat = [tuple(sorted(p)) for stage in stages for p in stage]
    assert sorted(flat) == sorted((i, j) for j in range(M) for i in range(j))


@pytest.mark.parametrize("weighted", [False, True])
def test_refit_from_moments_equals_the_batched_umeyama(weighted):
    rng = np.random.default_rng(9)
    for _ in range(20):
        n = int(rng.integers(3, 400))
        a = rng.standard_normal((n, 3))
        b = rng.uniform(0.1, 10) * a @ random_rotation(rng).T + rng.standard_normal(3)
        b += 0.1 * rng.standard_normal(b.shape)
        w = rng.uniform(0, 2, n) if weighted else np.ones(n)
        fit, peer = fit_from_moments(pair_features(a, b) @ w), umeyama(a, b, w)
        assert not peer.degenerate
        np.testing.assert_allclose(fit.matrix, _sim3_matrix(peer), rtol=1e-9, atol=1e-9)
    line = np.linspace(0, 1, 20)[:, None] * np.array([[1.0, 2.0, 3.0]])
    line -= line.mean(0)
    feats = pair_features(line, 2 * line)
    assert fit_from_moments(feats @ np.ones(20)) is None and umeyama(line, 2 * line).degenerate
    assert fit_from_moments(feats @ np.zeros(20)) is None


def _sim3_matrix(batch) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = batch.scale * batch.rotation
    m[:3, 3] = batch.translation
    return m
