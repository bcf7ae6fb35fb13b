"""The adaptive RANSAC threshold against far outliers (a few depth pixels at 65 m or 1e19).

The reference threshold is the paper's ``alpha ||max(P) - min(P)||`` of the clean camera
points, computed here with plain NumPy; the reference pose is the synthetic truth.
"""

import numpy as np
import pytest

from mirascene.demos.synthetic import synthesize_correspondences
from mirascene.geometry import estimate_similarity
from mirascene.geometry.align import adaptive_threshold, within_fences
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.transforms import rotation_angle

ALPHA = AlignConfig().alpha


def _plant_far_points(dst: np.ndarray) -> np.ndarray:
    """Three points 65 m down the optical axis (a 65535 mm sentinel) and one at 1e19."""
    bad = dst.copy()
    bad[[10, 20, 30]] = [0.3, -0.2, -65.535]
    bad[40] = [0.0, 0.0, -1e19]
    return bad


@pytest.mark.parametrize("seed", range(6))
def test_far_outliers_move_neither_threshold_nor_pose(seed):
    case = synthesize_correspondences(np.random.default_rng(seed), 1500, 0.0, 0.005)
    clean_delta = ALPHA * np.linalg.norm(np.ptp(case.dst, axis=0))
    dst = _plant_far_points(case.dst)
    raw_delta = ALPHA * np.linalg.norm(np.ptp(dst[:40], axis=0))  # the old, raw extent
    assert raw_delta > 10 * clean_delta  # the planted points would dominate it
    fit = estimate_similarity(case.src, dst, "ransac")
    assert fit.status == "ok"
    assert fit.threshold == pytest.approx(clean_delta, rel=0.10)
    assert adaptive_threshold(dst, ALPHA) == pytest.approx(clean_delta, rel=0.10)
    assert np.degrees(rotation_angle(fit.rotation, case.pose.rotation)) < 2.0
    assert fit.scale == pytest.approx(case.pose.scale, rel=0.02)
    # the far points are scored, as outliers: they stay in the ratio's denominator
    assert not fit.inliers[[10, 20, 30, 40]].any()
    assert fit.inlier_ratio == pytest.approx(fit.inliers.sum() / len(dst))


@pytest.mark.parametrize("method", ["umeyama", "irls"])
def test_far_outliers_do_not_enter_the_other_solvers(method):
    case = synthesize_correspondences(np.random.default_rng(3), 800, 0.0, 0.0)
    fit = estimate_similarity(case.src, _plant_far_points(case.dst), method)
    assert fit.status == "ok"
    assert np.degrees(rotation_angle(fit.rotation, case.pose.rotation)) < 1e-3


def test_threshold_is_the_papers_when_no_point_is_far():
    # 30% gross outliers inside twice the object's box are not far: every point counts
    case = synthesize_correspondences(np.random.default_rng(7), 2000, 0.3, 0.02)
    assert within_fences(case.dst).all()
    expected = ALPHA * np.linalg.norm(case.dst.max(0) - case.dst.min(0))
    assert estimate_similarity(case.src, case.dst).threshold == pytest.approx(expected, rel=1e-12)


def test_fences_by_hand():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0.0, 1.0, (4000, 3))
    q = np.quantile(pts, [0.05, 0.95], axis=0)
    r = np.linalg.norm(q[1] - q[0])  # about 0.9 sqrt(3) = 1.56
    probes = np.array(
        [
            [q[1, 0] + 0.9 * r, 0.5, 0.5],  # inside the fence on x
            [q[1, 0] + 1.1 * r, 0.5, 0.5],  # beyond it on x
            [0.5, q[0, 1] - 1.1 * r, 0.5],  # beyond it on y, the low side
            [0.5, 0.5, np.nan],  # not finite: never kept
        ]
    )
    keep = within_fences(np.concatenate([pts, probes]))
    assert keep[:4000].all()
    assert keep[4000:].tolist() == [True, False, False, False]


def test_flat_object_keeps_its_thin_side():
    # 96% of the points on the plane z = 0, 4% on a 0.2-deep side face: the fence is
    # isotropic (a robust diagonal), so a zero-width axis does not cut the side face off
    rng = np.random.default_rng(1)
    face = np.c_[rng.uniform(0, 1, (960, 2)), np.zeros(960)]
    side = np.c_[rng.uniform(0, 1, 40), np.zeros(40), rng.uniform(0, 0.2, 40)]
    assert within_fences(np.concatenate([face, side])).all()
