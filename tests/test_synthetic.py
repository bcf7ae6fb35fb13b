"""The synthetic correspondences reproduce the paper's error profile."""

import numpy as np
import pytest

from mirascene.synthetic import (
    PAPER_ERROR_QUANTILES,
    paper_like_errors,
    random_box_object,
    sample_box_surface,
    synthesize_correspondences,
)


def test_error_quantiles_match_the_paper():
    err = np.linalg.norm(paper_like_errors(np.random.default_rng(0), 400_000), axis=1)
    for q, value in PAPER_ERROR_QUANTILES.items():
        assert np.quantile(err, q) == pytest.approx(value, rel=0.12), q
    assert err.mean() == pytest.approx(0.097, rel=0.06)


def test_objects_fit_the_canonical_cube_and_points_lie_on_faces():
    rng = np.random.default_rng(1)
    for _ in range(20):
        boxes = random_box_object(rng)
        assert boxes.min() >= -0.5 and boxes.max() <= 0.5
        extent = boxes[:, 1].max(0) - boxes[:, 0].min(0)
        assert extent.max() == pytest.approx(0.9)
        pts = sample_box_surface(rng, boxes, 500)
        on_face = np.zeros(len(pts), bool)
        for lo, hi in boxes:
            inside = np.all((pts >= lo - 1e-12) & (pts <= hi + 1e-12), axis=1)
            face = np.any(np.isclose(pts, lo) | np.isclose(pts, hi), axis=1)
            on_face |= inside & face
        assert on_face.all()


def test_outliers_and_clean_pairs():
    case = synthesize_correspondences(np.random.default_rng(2), 4000, 0.3, 0.0)
    assert case.outliers.mean() == pytest.approx(0.3, abs=0.03)
    clean = ~case.outliers
    np.testing.assert_allclose(case.dst[clean], case.pose.apply(case.src[clean]), atol=1e-12)
    assert case.pose.translation[2] < 0  # in front of the OpenGL camera
