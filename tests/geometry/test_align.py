"""Robust similarity alignment: round trips, peer optimiser, planted outliers, degenerate input."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mirascene.demos.alignment import box_corners
from mirascene.demos.synthetic import synthesize_correspondences
from mirascene.evaluate.metrics import pose_error
from mirascene.geometry import estimate_similarity, ransac_iterations, umeyama
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.ransac import _count_inliers, _score_coefficients, _score_features
from mirascene.geometry.transforms import random_rotation, rotation_angle
from mirascene.geometry.types import Sim3

METHODS = ("umeyama", "ransac", "irls")


def random_sim3(rng, log10_scale):
    return Sim3(10.0**log10_scale, random_rotation(rng), rng.uniform(-5, 5, 3) * 10.0**log10_scale)


@pytest.mark.parametrize("method", METHODS)
@given(seed=st.integers(0, 2**32 - 1), log10_scale=st.floats(-2, 2))
def test_random_sim3_round_trip(method, seed, log10_scale):
    rng = np.random.default_rng(seed)
    truth = random_sim3(rng, log10_scale)
    src = rng.uniform(-0.5, 0.5, (200, 3))
    fit = estimate_similarity(src, truth.apply(src), method)
    assert fit.status == "ok"
    assert rotation_angle(fit.rotation, truth.rotation) < 1e-6
    assert fit.scale == pytest.approx(truth.scale, rel=1e-8)
    np.testing.assert_allclose(fit.translation, truth.translation, atol=1e-7 * max(1, truth.scale))
    np.testing.assert_allclose(fit.matrix, truth.matrix, atol=1e-6 * max(1, truth.scale))
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0)
    assert fit.inliers.all() and fit.inlier_ratio == 1.0


def test_vectorised_scoring_equals_direct_residuals():
    rng = np.random.default_rng(5)
    a, b = rng.standard_normal((400, 3)), rng.standard_normal((400, 3))
    hyp = umeyama(a[rng.integers(0, 400, (32, 6))], b[rng.integers(0, 400, (32, 6))])
    fast = _score_coefficients(hyp) @ _score_features(a, b)
    direct = np.stack(
        [
            np.sum((b - hyp.scale[k] * a @ hyp.rotation[k].T - hyp.translation[k]) ** 2, axis=1)
            for k in range(32)
        ]
    )
    np.testing.assert_allclose(fast, direct, rtol=2e-5, atol=2e-4)


def test_ransac_iteration_bound_by_hand():
    # w = 0.5, m = 6, p = 0.99: log(0.01) / log(1 - 1/64) = 292.4 -> 293
    assert ransac_iterations(0.5, 6, 0.99) == 293
    assert ransac_iterations(1.0, 6, 0.99) == 1
    assert ransac_iterations(0.0, 6, 0.99) == math.inf


@pytest.mark.parametrize("outlier_ratio", [0.3, 0.5])
def test_ransac_rejects_planted_outliers(outlier_ratio):
    for seed in range(5):
        case = synthesize_correspondences(np.random.default_rng(seed), 3000, outlier_ratio, 0.002)
        fit = estimate_similarity(case.src, case.dst, "ransac")
        plain = estimate_similarity(case.src, case.dst, "umeyama")
        assert fit.status == "ok"
        assert rotation_angle(fit.rotation, case.pose.rotation) < np.deg2rad(0.5)
        assert fit.scale == pytest.approx(case.pose.scale, rel=0.01)
        # The planted outliers are rejected: flagged inliers are genuine, genuine ones kept.
        assert np.mean(~case.outliers[fit.inliers]) > 0.97
        assert np.mean(fit.inliers[~case.outliers]) > 0.9
        assert rotation_angle(plain.rotation, case.pose.rotation) > rotation_angle(
            fit.rotation, case.pose.rotation
        )


def test_paper_like_long_tailed_errors():
    ious = {m: [] for m in METHODS}
    for seed in range(8):
        case = synthesize_correspondences(np.random.default_rng(seed), 3000, 0.0, "paper")
        corners = box_corners(case.boxes)
        for m in METHODS:
            fit = estimate_similarity(case.src, case.dst, m)
            assert fit.status == "ok"
            err = pose_error(fit.transform, case.pose, corners)
            ious[m].append(err.box_iou)
            if m == "ransac":
                assert err.rotation_deg < 2.0 and err.scale_rel < 0.02
    assert np.mean(ious["ransac"]) > np.mean(ious["umeyama"])
    assert np.mean(ious["ransac"]) > 0.95


def test_seeded_ransac_is_deterministic():
    case = synthesize_correspondences(np.random.default_rng(9), 5000, 0.6, "paper")
    a = estimate_similarity(case.src, case.dst, seed=7)
    b = estimate_similarity(case.src, case.dst, seed=7)
    np.testing.assert_array_equal(a.matrix, b.matrix)
    np.testing.assert_array_equal(a.inliers, b.inliers)
    assert a.iterations == b.iterations and a.hit_iteration_cap == b.hit_iteration_cap
    # about 30% inliers (60% outliers, long-tailed noise): the bound runs past the former cap
    # of 1000 and stops below the hard limit
    assert 1000 < a.iterations < AlignConfig().max_iterations and not a.hit_iteration_cap


def test_early_stop_on_clean_data():
    case = synthesize_correspondences(np.random.default_rng(2), 2000, 0.0, 0.001)
    fit = estimate_similarity(case.src, case.dst)
    assert fit.iterations <= AlignConfig().batch_size


def test_too_few_points_is_insufficient():
    rng = np.random.default_rng(0)
    src = rng.standard_normal((5, 3))
    for method in METHODS:
        fit = estimate_similarity(
            src[: 5 if method == "ransac" else 2], src[: 5 if method == "ransac" else 2], method
        )
        assert fit.status == "insufficient"
        assert np.isfinite(fit.matrix).all()


@pytest.mark.parametrize("method", METHODS)
def test_collinear_and_repeated_points_are_degenerate(method):
    t = np.linspace(0, 1, 50)[:, None]
    line = t * np.array([[1.0, 2.0, 3.0]])
    assert estimate_similarity(line, 2 * line + 1, method).status == "degenerate"
    same = np.ones((50, 3))
    fit = estimate_similarity(same, same, method)
    assert fit.status == "degenerate"
    assert np.isfinite(fit.matrix).all() and not np.isnan(fit.inlier_ratio)


@pytest.mark.parametrize("method", METHODS)
def test_nan_and_inf_pairs_are_dropped(method):
    rng = np.random.default_rng(1)
    truth = random_sim3(rng, 0.3)
    src = rng.uniform(-0.5, 0.5, (300, 3))
    dst = truth.apply(src)
    src[:10, 0] = np.nan
    dst[10:20, 2] = np.inf
    fit = estimate_similarity(src, dst, method)
    assert fit.status == "ok"
    assert not fit.inliers[:20].any() and fit.inliers[20:].all()
    assert fit.inlier_ratio == 1.0
    assert rotation_angle(fit.rotation, truth.rotation) < 1e-6
    for v in (fit.residuals.mean, fit.residuals.max, fit.scale):
        assert np.isfinite(v)
    all_nan = estimate_similarity(np.full((50, 3), np.nan), dst[:50], method)
    assert all_nan.status == "insufficient" and np.isfinite(all_nan.matrix).all()


def test_bad_arguments_raise_clear_errors():
    pts = np.zeros((10, 3))
    with pytest.raises(ValueError, match="shape"):
        estimate_similarity(pts, np.zeros((9, 3)))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        estimate_similarity(np.zeros((10, 2)), np.zeros((10, 2)))
    with pytest.raises(ValueError, match="method"):
        estimate_similarity(pts, pts, "lstsq")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="non-negative"):
        estimate_similarity(pts, pts, "umeyama", weights=-np.ones(10))
    with pytest.raises(ValueError, match="sample_size"):
        AlignConfig(sample_size=2)


def test_weights_zero_drop_pairs():
    rng = np.random.default_rng(8)
    truth = random_sim3(rng, 0.0)
    src = rng.standard_normal((100, 3))
    dst = truth.apply(src)
    dst[:30] += 5.0  # corrupted pairs, weighted out
    w = np.ones(100)
    w[:30] = 0
    fit = estimate_similarity(src, dst, "umeyama", weights=w)
    assert rotation_angle(fit.rotation, truth.rotation) < 1e-8


def test_irls_downweights_outliers():
    case = synthesize_correspondences(np.random.default_rng(11), 3000, 0.1, 0.003)
    irls = estimate_similarity(case.src, case.dst, "irls")
    plain = estimate_similarity(case.src, case.dst, "umeyama")
    err = lambda f: abs(f.scale / case.pose.scale - 1)
    assert irls.iterations > 1
    assert err(irls) < 0.5 * err(plain)


def test_count_inliers_matches_a_direct_count():
    rng = np.random.default_rng(6)
    a, b = rng.standard_normal((500, 3)), rng.standard_normal((500, 3))
    hyp = umeyama(a[rng.integers(0, 500, (150, 6))], b[rng.integers(0, 500, (150, 6))])
    thr2 = np.float32(1.5)
    direct = [
        int(
            np.sum(
                np.sum((b - hyp.scale[k] * a @ hyp.rotation[k].T - hyp.translation[k]) ** 2, axis=1)
                < thr2
            )
        )
        for k in range(150)
    ]
    counts = _count_inliers(_score_coefficients(hyp), _score_features(a, b), thr2, chunk=64)
    assert np.abs(counts - direct).max() <= 1  # float32 rounding at the threshold


def test_threshold_is_alpha_times_the_camera_diagonal():
    case = synthesize_correspondences(np.random.default_rng(12), 1000, 0.2, 0.01)
    diag = np.linalg.norm(case.dst.max(0) - case.dst.min(0))
    for method in METHODS:
        fit = estimate_similarity(case.src, case.dst, method, config=AlignConfig(alpha=0.03))
        assert fit.threshold == pytest.approx(0.03 * diag)
        r = np.linalg.norm(case.dst - fit.transform.apply(case.src), axis=1)
        np.testing.assert_array_equal(fit.inliers, r < fit.threshold)
    assert estimate_similarity(case.src, case.dst, threshold=0.5).threshold == 0.5


@pytest.mark.parametrize("method", METHODS)
def test_fewer_inliers_than_n_min_is_insufficient(method):
    rng = np.random.default_rng(13)
    src = rng.standard_normal((8, 3))
    fit = estimate_similarity(src, 2 * src + 1, method)
    assert fit.status == "insufficient"  # exact, but 8 < n_min = 10
    assert fit.scale == pytest.approx(2.0)
    ok = estimate_similarity(src, 2 * src + 1, method, config=AlignConfig(min_inliers=8))
    assert ok.status == "ok"


def test_ransac_refits_use_the_weights():
    case = synthesize_correspondences(np.random.default_rng(14), 2000, 0.0, 0.02)
    w = np.random.default_rng(15).uniform(0.1, 1.0, 2000)
    weighted = estimate_similarity(case.src, case.dst, weights=w)
    plain = estimate_similarity(case.src, case.dst)
    assert weighted.iterations == plain.iterations  # same hypotheses ...
    assert not np.allclose(weighted.matrix, plain.matrix)  # ... different weighted refits
    constant = estimate_similarity(case.src, case.dst, weights=np.full(2000, 3.0))
    np.testing.assert_allclose(constant.matrix, plain.matrix, atol=1e-12)  # only ratios count


def test_early_stop_follows_the_bound():
    case = synthesize_correspondences(np.random.default_rng(16), 2000, 0.45, 0.0)
    fit = estimate_similarity(case.src, case.dst)
    w = 1 - case.outliers.mean()
    bound = ransac_iterations(w, 6, 0.99)
    assert AlignConfig().batch_size < bound < AlignConfig().max_iterations
    assert fit.iterations == bound
    assert 1 <= fit.refinements <= AlignConfig().refinements


def test_subsampling_to_max_points():
    case = synthesize_correspondences(np.random.default_rng(17), 12000, 0.3, 0.002)
    fit = estimate_similarity(case.src, case.dst)
    assert fit.status == "ok" and fit.inliers.shape == (12000,)
    assert np.mean(fit.inliers[~case.outliers]) > 0.9  # inliers judged on all pairs
    assert rotation_angle(fit.rotation, case.pose.rotation) < np.deg2rad(0.5)


def test_extreme_scales_are_handled():
    rng = np.random.default_rng(18)
    src = rng.uniform(-0.5, 0.5, (200, 3))
    r = random_rotation(rng)
    for scale in (1e-150, 1e120):
        dst = scale * src @ r.T
        for method in METHODS:
            fit = estimate_similarity(src, dst, method)
            assert fit.status == "ok", (scale, method)
            assert fit.scale == pytest.approx(scale, rel=1e-8)


def test_non_finite_weights_raise():
    pts = np.random.default_rng(19).standard_normal((20, 3))
    for bad in (np.full(20, np.nan), np.full(20, -np.inf)):
        with pytest.raises(ValueError, match="finite"):
            estimate_similarity(pts, pts, weights=bad)
    with pytest.raises(ValueError, match="threshold"):
        estimate_similarity(pts, pts, threshold=np.ones(3))
