"""The compiled ICP (:mod:`mirascene.evaluate.kernels`) against its references: each pass's
cached correspondences against fresh k-d tree queries, its moments against numpy's, the
updates from moments against closed forms, and whole ICP runs with and without numba."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mirascene.evaluate import grid, icp
from mirascene.evaluate.grid import PointGrid, have_numba
from mirascene.geometry.transforms import axis_angle_to_matrix

needs_numba = pytest.mark.skipif(not have_numba(), reason="numba is not installed")


def _scene(seed, n=3000, m=4000):
    """Target points on a plane patch and a sphere with unit normals; a noisy source subset
    with a planted far-away point."""
    rng = np.random.default_rng(seed)
    plane = np.c_[rng.random((m // 2, 2)), np.zeros(m // 2)]
    s = rng.normal(size=(m - m // 2, 3))
    s /= np.linalg.norm(s, axis=1)[:, None]
    target = np.concatenate([plane, 0.3 * s + 0.5])
    normals = np.concatenate([np.tile([0.0, 0, 1], (m // 2, 1)), s])
    normals[::97] = 0.0  # some targets without a normal
    source = target[rng.choice(m, n, replace=False)] + rng.normal(0, 0.01, (n, 3))
    source[0] = (5.0, 5.0, 5.0)  # nothing within reach, ever
    return rng, target, normals, source


def _rigid(rng, scale):
    m = np.eye(4)
    m[:3, :3] = axis_angle_to_matrix(rng.normal(0, scale, 3))
    m[:3, 3] = rng.normal(0, scale, 3)
    return m


@needs_numba
@pytest.mark.parametrize("seed", [0, 1])
def test_cached_correspondences_equal_fresh_queries(seed):
    """Over 25 converging rigid motions the pass finds every point's nearest target within the
    radius exactly as a fresh k-d tree query does, with far fewer queries."""
    rng, target, normals, source = _scene(seed)
    passes = icp._CompiledPasses(source, target, normals, 0.03, None, None)
    tree = cKDTree(passes.grid.points)
    m = _rigid(rng, 0.02)
    for step in range(25):
        passes.run(m)
        moved = icp.apply_rigid(m, passes.src)
        d, i = tree.query(moved, distance_upper_bound=0.03)
        found = np.isfinite(d)
        np.testing.assert_array_equal(np.isfinite(passes.near), found)
        np.testing.assert_array_equal(passes.best[found], i[found])
        np.testing.assert_allclose(passes.near[found], d[found], rtol=0, atol=1e-12)
        assert (passes.best[~found] == -1).all()
        m = _rigid(rng, 0.01 * 0.7**step) @ m
    assert not np.isfinite(passes.near[np.flatnonzero((passes.src == 5.0).all(1))]).any()
    assert passes.queried < 0.5 * 25 * len(source)  # the point of the cache


@needs_numba
@pytest.mark.parametrize("tukey", [None, 0.02])
@pytest.mark.parametrize("plane", [False, True])
def test_pass_moments_equal_numpy(plane, tukey):
    rng, target, normals, source = _scene(2)
    passes = icp._CompiledPasses(source, target, normals if plane else None, 0.05, tukey, None)
    m = _rigid(rng, 0.01)
    mom = passes.run(m)
    sel = np.flatnonzero(np.isfinite(passes.near))
    p = icp.apply_rigid(m, passes.src)[sel]
    q = passes.grid.points[passes.best[sel]]
    n = passes.normals[passes.best[sel]] if plane else None
    ref = icp.icp_moments(p, q, np.linalg.norm(p - q, axis=1), n, tukey)
    np.testing.assert_allclose(mom, ref, rtol=1e-10, atol=1e-9)
    assert mom[0] > 100 and (mom[18] > 100) == plane


def test_rigid_step_recovers_an_exact_motion():
    """Noise-free pairs ``q = R p + t``: the update from their moments is ``(R, t)``."""
    rng = np.random.default_rng(3)
    p = rng.normal(size=(200, 3))
    r = axis_angle_to_matrix(np.array([0.3, -0.2, 0.5]))
    q = p @ r.T + (0.1, -0.4, 0.2)
    step = icp._rigid_step(icp.icp_moments(p, q, np.linalg.norm(p - q, axis=1)))
    np.testing.assert_allclose(step[:3, :3], r, atol=1e-12)
    np.testing.assert_allclose(step[:3, 3], (0.1, -0.4, 0.2), atol=1e-12)
    collinear = np.outer(np.arange(10.0), (1.0, 2.0, 3.0))
    assert icp._rigid_step(icp.icp_moments(collinear, collinear, np.zeros(10))) is None


def test_rigid_step_refuses_degenerate_moments():
    line = np.outer(np.arange(10.0), (1.0, 2.0, 3.0))
    rng = np.random.default_rng(5)
    for mom in (
        icp.icp_moments(line, line, np.zeros(10)),  # collinear
        icp.icp_moments(np.ones((4, 3)), rng.normal(size=(4, 3)), np.ones(4)),  # one point
        np.zeros(icp.MOMENTS),  # no correspondences
        np.full(icp.MOMENTS, np.nan),
    ):
        assert icp._rigid_step(mom) is None


def test_plane_step_is_the_weighted_least_squares():
    """The update from moments equals a direct solve of ``min sum w (J x + r)^2``."""
    rng = np.random.default_rng(4)
    p, q = rng.normal(size=(300, 3)), rng.normal(size=(300, 3))
    n = rng.normal(size=(300, 3))
    n /= np.linalg.norm(n, axis=1)[:, None]
    r = np.einsum("ij,ij->i", p - q, n)
    w = np.where(np.abs(r) < 1.5, (1 - (r / 1.5) ** 2) ** 2, 0.0)
    jac = np.c_[np.cross(p, n), n] * np.sqrt(w)[:, None]
    x = np.linalg.lstsq(jac, -np.sqrt(w) * r, rcond=None)[0]
    step = icp._plane_step(icp.icp_moments(p, q, np.zeros(300), n, 1.5))
    np.testing.assert_allclose(step[:3, :3], icp._euler_zyx(x[:3]), atol=1e-12)
    np.testing.assert_allclose(step[:3, 3], x[3:], atol=1e-12)


@needs_numba
@pytest.mark.parametrize("kind", ["point", "plane", "tukey"])
def test_icp_same_with_and_without_numba(kind, monkeypatch):
    rng, target, normals, _ = _scene(5)
    source = icp.apply_rigid(_rigid(rng, 0.05), target[::2]) + rng.normal(0, 0.002, (2000, 3))

    def run():
        if kind == "point":
            return icp.icp_point_to_point(source, target, 0.1, iterations=60)
        tukey = 0.05 if kind == "tukey" else None
        return icp.icp_point_to_plane(source, target, normals, 0.1, None, 60, tukey)

    compiled = run()
    monkeypatch.setattr(grid, "have_numba", lambda: False)
    reference = run()
    assert compiled.iterations == reference.iterations > 3
    np.testing.assert_allclose(compiled.rotation, reference.rotation, atol=1e-10)
    np.testing.assert_allclose(compiled.translation, reference.translation, atol=1e-10)
    assert compiled.fitness == reference.fitness > 0.9
    assert compiled.inlier_rmse == pytest.approx(reference.inlier_rmse, rel=1e-9)


@needs_numba
def test_shared_grid_gives_the_same_fit():
    rng, target, _, _ = _scene(6)
    source = icp.apply_rigid(_rigid(rng, 0.03), target[::3])
    alone = icp.icp_point_to_point(source, target, 0.1)
    shared = icp.icp_point_to_point(source, target, 0.1, target_grid=PointGrid.build(target))
    np.testing.assert_array_equal(alone.rotation, shared.rotation)
    assert alone.iterations == shared.iterations
