"""Joint shared-up solver: exact recovery, one up for all, and better than per-object fits."""

import numpy as np
import pytest

from mirascene.demos.synthetic import random_pose, synthesize_correspondences
from mirascene.geometry import estimate_similarity
from mirascene.geometry.joint import estimate_joint_similarity, fit_given_up
from mirascene.geometry.transforms import random_rotation, rotation_angle, rotation_between

EZ = np.array([0.0, 0.0, 1.0])


def scene(seed, objects, points, outliers, noise):
    rng = np.random.default_rng(seed)
    up = random_rotation(rng)
    cases = [
        synthesize_correspondences(rng, points, outliers, noise, pose=random_pose(rng, up=up))
        for _ in range(objects)
    ]
    return up[:, 2], cases


def test_fit_given_up_recovers_exact_pose():
    up, cases = scene(0, 3, 200, 0.0, 0.0)
    r_up = rotation_between(EZ, up)
    for c in cases:
        f = fit_given_up(c.src, c.dst, r_up, delta=0.01)
        assert f.scale == pytest.approx(c.pose.scale, rel=1e-10)
        assert f.cost == pytest.approx(0.0, abs=1e-12)


def test_exact_scene_is_recovered_with_the_true_up():
    up, cases = scene(1, 4, 300, 0.0, 0.0)
    joint = estimate_joint_similarity([c.src for c in cases], [c.dst for c in cases])
    assert joint.status == "ok"
    assert np.degrees(np.arccos(np.clip(joint.up @ up, -1, 1))) < 1e-5
    for fit, c in zip(joint.fits, cases):
        assert fit.status == "ok" and fit.method == "joint"
        assert rotation_angle(fit.rotation, c.pose.rotation) < 1e-6
        assert fit.scale == pytest.approx(c.pose.scale, rel=1e-8)


def test_noisy_scene_recovers_the_true_up():
    errs = []
    for seed in range(4):
        up, cases = scene(20 + seed, 5, 300, 0.3, "paper")
        joint = estimate_joint_similarity([c.src for c in cases], [c.dst for c in cases])
        errs.append(np.degrees(np.arccos(np.clip(joint.up @ up, -1, 1))))
        for fit in joint.fits:  # every output rotation follows the estimated up
            np.testing.assert_allclose(fit.rotation @ EZ, joint.up, atol=1e-10)
    assert np.mean(errs) < 1.0


def test_joint_beats_per_object_fits_when_noisy():
    ind, jnt = [], []
    for seed in range(6):
        _, cases = scene(100 + seed, 6, 300, 0.3, "paper")
        fits = [estimate_similarity(c.src, c.dst) for c in cases]
        joint = estimate_joint_similarity(
            [c.src for c in cases], [c.dst for c in cases], initial=fits
        )
        ind += [rotation_angle(f.rotation, c.pose.rotation) for f, c in zip(fits, cases)]
        jnt += [rotation_angle(f.rotation, c.pose.rotation) for f, c in zip(joint.fits, cases)]
    assert np.mean(jnt) < 0.8 * np.mean(ind)
    assert np.median(jnt) < np.median(ind)


def test_failed_object_passes_through():
    _, cases = scene(3, 3, 300, 0.0, 0.001)
    sources = [c.src for c in cases] + [np.zeros((3, 3))]
    targets = [c.dst for c in cases] + [np.zeros((3, 3))]
    joint = estimate_joint_similarity(sources, targets)
    assert joint.status == "ok"
    assert joint.fits[-1].status == "insufficient"
    assert all(f.ok for f in joint.fits[:-1])
    none = estimate_joint_similarity([np.zeros((3, 3))], [np.zeros((3, 3))])
    assert none.status == "insufficient"


def test_failed_object_has_no_angle():
    _, cases = scene(5, 2, 300, 0.0, 0.001)
    joint = estimate_joint_similarity(
        [cases[0].src, np.zeros((3, 3))], [cases[0].dst, np.zeros((3, 3))]
    )
    assert np.isfinite(joint.angles[0]) and np.isnan(joint.angles[1])


def test_bad_arguments_raise():
    pts = np.zeros((10, 3))
    with pytest.raises(ValueError, match="sources"):
        estimate_joint_similarity([pts], [])
    with pytest.raises(ValueError, match="initial"):
        estimate_joint_similarity([pts, pts], [pts, pts], initial=[])
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        estimate_joint_similarity([pts], [np.zeros((9, 3))])
    with pytest.raises(ValueError, match="rounds"):
        estimate_joint_similarity([pts], [pts], rounds=0)
