"""The ICP's correspondence cache against fresh k-d tree queries (the reference), its numba
kernel against the vectorised numpy check and the plain-Python loop it compiles, and an ICP
with and without the cache."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mirascene.evaluate.icp import icp_point_to_point
from mirascene.evaluate.nearest import (
    NearestCache,
    _check_fast,
    _check_loop,
    _check_numpy,
    have_numba,
)

needs_numba = pytest.mark.skipif(not have_numba(), reason="numba is not installed")


def _fresh(tree, points, max_distance):
    d, i = tree.query(points, distance_upper_bound=max_distance)
    sel = np.flatnonzero(np.isfinite(d))
    return sel, i[sel], d[sel]


def _moving(seed, n=3000, m=4000, steps=25):
    """Target points on a plane patch and a sphere; a source that moves by shrinking random
    rigid-ish steps plus jitter (ICP-like), with a planted far-away point."""
    rng = np.random.default_rng(seed)
    plane = np.c_[rng.random((m // 2, 2)), np.zeros(m // 2)]
    sphere = rng.normal(size=(m - m // 2, 3))
    target = np.concatenate([plane, 0.3 * sphere / np.linalg.norm(sphere, axis=1)[:, None] + 0.5])
    source = target[rng.choice(m, n, replace=False)] + rng.normal(0, 0.01, (n, 3))
    source[0] = (5.0, 5.0, 5.0)  # nothing within reach, ever
    frames = []
    for k in range(steps):
        frames.append(source.copy())
        source = (
            source + rng.normal(0, 0.004 * 0.7**k, 3) + rng.normal(0, 0.002 * 0.7**k, source.shape)
        )
    return target, frames


@needs_numba
@pytest.mark.parametrize("seed", [0, 1])
def test_cache_equals_fresh_queries(seed):
    target, frames = _moving(seed)
    tree = cKDTree(target)
    cache = NearestCache(tree, target, 0.03, k=4, compiled=True)
    for points in frames:
        sel, idx, dist = cache.update(points)
        ref_sel, ref_idx, ref_dist = _fresh(tree, points, 0.03)
        np.testing.assert_array_equal(sel, ref_sel)
        np.testing.assert_array_equal(idx, ref_idx)
        np.testing.assert_allclose(dist, ref_dist, rtol=0, atol=1e-12)
        assert 0 not in sel  # the far point
    # the point of the cache: converging motion needs far fewer than one query per point and call
    assert cache.queried < 0.5 * sum(len(f) for f in frames)


def test_uncompiled_cache_is_fresh_queries():
    target, frames = _moving(2, steps=3)
    tree = cKDTree(target)
    cache = NearestCache(tree, target, 0.03, compiled=False)
    for points in frames:
        for a, b in zip(cache.update(points), _fresh(tree, points, 0.03), strict=True):
            np.testing.assert_array_equal(a, b)
    assert cache.queried == sum(len(f) for f in frames)


def _check_inputs(seed, n=300, k=4):
    rng = np.random.default_rng(seed)
    target = rng.random((500, 3))
    ref = rng.random((n, 3))
    tree = cKDTree(target)
    dist, cand = tree.query(ref, k=k, distance_upper_bound=0.08)
    dk = np.minimum(dist[:, -1], 0.08)
    points = ref + rng.normal(0, 0.01, ref.shape)
    padded = np.concatenate([target, np.full((1, 3), np.inf)])
    return points, ref, padded, cand, dk, 0.08, 0.05


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_check_loop_matches_numpy_reference(seed):
    args = _check_inputs(seed)
    near, best, stale = _check_loop(*args)
    ref_near, ref_best, ref_stale = _check_numpy(*args)
    np.testing.assert_allclose(near, ref_near, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(best, ref_best)
    np.testing.assert_array_equal(stale, ref_stale)
    assert stale.any() and not stale.all()  # both outcomes occur in these cases
    assert (best == -1).any()  # and points without candidates


@needs_numba
def test_compiled_check_matches_loop():
    args = _check_inputs(3)
    for a, b in zip(_check_fast()(*args), _check_loop(*args), strict=True):
        np.testing.assert_array_equal(a, b)


def test_cache_rejects_bad_settings():
    tree = cKDTree(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="k >= 1"):
        NearestCache(tree, np.zeros((3, 3)), 0.1, k=0)
    with pytest.raises(ValueError, match="margin > 1"):
        NearestCache(tree, np.zeros((3, 3)), 0.1, margin=1.0)


@needs_numba
def test_icp_same_with_and_without_cache(monkeypatch):
    import mirascene.evaluate.nearest as nearest

    rng = np.random.default_rng(4)
    target, _ = _moving(5, steps=1)
    c, s = np.cos(0.1), np.sin(0.1)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    source = target[::2] @ rot.T + (0.02, -0.01, 0.0) + rng.normal(0, 0.002, (len(target[::2]), 3))
    cached = icp_point_to_point(source, target, 0.1, iterations=60)
    monkeypatch.setattr(nearest, "have_numba", lambda: False)
    fresh = icp_point_to_point(source, target, 0.1, iterations=60)
    assert cached.iterations == fresh.iterations > 3
    np.testing.assert_allclose(cached.rotation, fresh.rotation, atol=1e-12)
    np.testing.assert_allclose(cached.translation, fresh.translation, atol=1e-12)
    assert cached.fitness == fresh.fitness
