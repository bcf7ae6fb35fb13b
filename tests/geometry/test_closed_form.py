"""Closed-form similarity solvers: weighted Umeyama against a brute-force least-squares
minimiser, and the batched Horn quaternion solver against Umeyama (fast path vs reference)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from mirascene.geometry.closed_form import horn_similarity, umeyama
from mirascene.geometry.transforms import random_rotation, rotation_angle


@given(seed=st.integers(0, 2**32 - 1))
def test_weighted_umeyama_matches_brute_force_least_squares(seed):
    rng = np.random.default_rng(seed)
    src = rng.standard_normal((30, 3))
    dst = 2.5 * src @ random_rotation(rng).T + 1.0 + 0.3 * rng.standard_normal((30, 3))
    w = rng.uniform(0.1, 3.0, 30)
    fit = umeyama(src, dst, w)

    def resid(p):  # sqrt(w) * (dst - s R src - t), s = exp(p0), R = exp([p1..p3])
        r = Rotation.from_rotvec(p[1:4]).as_matrix()
        return (np.sqrt(w)[:, None] * (dst - np.exp(p[0]) * src @ r.T - p[4:])).ravel()

    init = np.concatenate(
        [[np.log(fit.scale)], Rotation.from_matrix(fit.rotation).as_rotvec(), fit.translation]
    ) + 0.2 * rng.standard_normal(7)
    ref = least_squares(resid, init, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    mine = np.concatenate(
        [[np.log(fit.scale)], Rotation.from_matrix(fit.rotation).as_rotvec(), fit.translation]
    )
    assert 0.5 * np.sum(resid(mine) ** 2) <= ref.cost * (1 + 1e-9) + 1e-12
    np.testing.assert_allclose(np.exp(ref.x[0]), fit.scale, rtol=1e-5)
    ref_r = Rotation.from_rotvec(ref.x[1:4]).as_matrix()
    assert rotation_angle(ref_r, fit.rotation) < 1e-5
    np.testing.assert_allclose(ref.x[4:], fit.translation, atol=1e-5)


def test_umeyama_is_reflection_safe():
    rng = np.random.default_rng(3)
    src = rng.standard_normal((50, 3))
    dst = src * np.array([1.0, 1.0, -1.0])  # a mirror image: no rotation reproduces it
    fit = umeyama(src, dst)
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(fit.rotation @ fit.rotation.T, np.eye(3), atol=1e-12)


def test_umeyama_batches_agree_with_single_calls():
    rng = np.random.default_rng(4)
    src, dst = rng.standard_normal((5, 7, 3)), rng.standard_normal((5, 7, 3))
    batch = umeyama(src, dst)
    for k in range(5):
        one = umeyama(src[k], dst[k])
        np.testing.assert_allclose(batch.rotation[k], one.rotation, atol=1e-12)
        np.testing.assert_allclose(batch.scale[k], one.scale, rtol=1e-12)


@given(seed=st.integers(0, 2**32 - 1), m=st.integers(3, 12))
def test_horn_matches_umeyama(seed, m):
    rng = np.random.default_rng(seed)
    src = rng.standard_normal((64, m, 3))
    dst = rng.uniform(0.1, 10) * src @ random_rotation(rng).T + 0.3 * rng.standard_normal(
        (64, m, 3)
    )
    dst[:8] = rng.standard_normal((8, m, 3))  # unrelated sets: rotations with det(S) < 0
    dst[8:12] = src[8:12] * [1.0, 1.0, -1.0]  # mirror images
    fast, ref = horn_similarity(src, dst), umeyama(src, dst, rank_tol=1e-4)
    ok = ~ref.degenerate & ~fast.degenerate
    sv = np.linalg.svd(
        np.swapaxes(dst - dst.mean(1, keepdims=True), 1, 2) @ (src - src.mean(1, keepdims=True)),
        compute_uv=False,
    )
    well_posed = sv[:, 1] > 1e-2 * sv[:, 0]
    np.testing.assert_array_equal(fast.degenerate[well_posed], ref.degenerate[well_posed])
    assert ok[well_posed].all()
    np.testing.assert_allclose(fast.rotation[ok], ref.rotation[ok], atol=1e-8)
    np.testing.assert_allclose(fast.scale[ok], ref.scale[ok], rtol=1e-8)
    np.testing.assert_allclose(fast.translation[ok], ref.translation[ok], atol=1e-8)
    np.testing.assert_allclose(np.linalg.det(fast.rotation), 1.0, atol=1e-12)


def test_horn_is_precise_far_from_the_origin():
    rng = np.random.default_rng(1)
    src = 1e4 + 1e-3 * rng.standard_normal((16, 6, 3))
    dst = 2.0 * src @ random_rotation(rng).T + 5.0
    np.testing.assert_allclose(horn_similarity(src, dst).scale, 2.0, rtol=1e-6)


def test_horn_flags_collinear_and_coincident_sets():
    rng = np.random.default_rng(0)
    line = np.linspace(0, 1, 6)[None, :, None] * rng.standard_normal((4, 1, 3))
    same = np.ones((4, 6, 3))
    fit = horn_similarity(np.concatenate([line, same]), np.concatenate([2 * line, same]))
    assert fit.degenerate.all()
    assert np.isfinite(fit.rotation).all() and np.isfinite(fit.scale).all()
