"""Synthetic correspondences and scenes: the paper's error profile, exact maps, and an
end-to-end pass of a scene through correspondences and alignment."""

import numpy as np
import pytest

from mirascene.demos.alignment import box_corners
from mirascene.demos.synthetic import (
    PAPER_ERROR_QUANTILES,
    paper_like_errors,
    random_box_object,
    sample_box_surface,
    synthesize_correspondences,
    synthesize_scene,
)
from mirascene.evaluate.metrics import pose_error
from mirascene.geometry import (
    estimate_joint_similarity,
    estimate_similarity,
    extract_scene_correspondences,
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


def test_scene_maps_are_consistent_with_the_poses():
    scene = synthesize_scene(np.random.default_rng(3), objects=4, size=128)
    assert scene.masks.sum(axis=0).max() == 1  # visible masks are disjoint
    lateral = scene.depth / scene.intrinsics[0, 0]  # one pixel in camera units at that depth
    for ccm, mask, pose in zip(scene.ccms, scene.masks, scene.poses):
        assert mask.sum() > 50
        assert pose.rotation[:, 2] @ [0.0, 1.0, 0.0] > np.cos(np.deg2rad(15))  # upright
        err = np.linalg.norm(pose.apply(ccm[mask]) - scene.pcm[mask], axis=1)
        assert np.all(err <= lateral[mask] * 0.75)  # sub-pixel: the sample lies in its pixel
        assert np.all(np.abs(ccm[mask]) <= 0.5)
        assert np.all(ccm[~mask] == 0)


def test_scene_end_to_end_through_correspondences_and_alignment():
    scene = synthesize_scene(np.random.default_rng(4), objects=5, size=160, ccm_noise="paper")
    corr = extract_scene_correspondences(scene.ccms, scene.pcm, scene.masks)
    fits = [estimate_similarity(c.canonical, c.camera) for c in corr]
    joint = estimate_joint_similarity(
        [c.canonical for c in corr], [c.camera for c in corr], initial=fits
    )
    for fits_k in (fits, joint.fits):
        ious = [
            pose_error(f.transform, p, box_corners(b)).box_iou
            for f, p, b in zip(fits_k, scene.poses, scene.boxes)
        ]
        assert all(f.ok for f in fits_k)
        assert np.mean(ious) > 0.9
