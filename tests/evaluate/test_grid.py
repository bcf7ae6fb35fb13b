"""The uniform-grid nearest neighbours against ``scipy.spatial.cKDTree`` (the reference), and
the grid layout (cell sort) against numpy."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from mirascene.evaluate import grid
from mirascene.evaluate.grid import PointGrid, have_numba, knn, nearest

needs_numba = pytest.mark.skipif(not have_numba(), reason="numba is not installed")


def _clouds(seed, n=3000, m=2500):
    """A target on a sphere, a plane patch and a line (a grid's awkward cases), and queries
    near it, inside its box but far from it, and outside its box."""
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(m // 2, 3))
    sphere = 0.3 * s / np.linalg.norm(s, axis=1)[:, None] + 0.5
    plane = np.c_[rng.random((m // 4, 2)), np.zeros(m // 4)]
    line = np.c_[
        np.zeros(m - m // 2 - m // 4),
        np.zeros(m - m // 2 - m // 4),
        rng.random(m - m // 2 - m // 4),
    ]
    target = np.concatenate([sphere, plane, line])
    near = target[rng.choice(m, n - 40)] + rng.normal(0, 0.01, (n - 40, 3))
    inside = rng.random((20, 3))
    outside = rng.normal(0, 3, (20, 3))
    return target, np.concatenate([near, inside, outside])


@needs_numba
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize(("k", "reach"), [(1, np.inf), (4, 0.05), (8, np.inf), (3, 0.002)])
def test_knn_equals_kdtree(seed, k, reach):
    target, queries = _clouds(seed)
    d, i = knn(PointGrid.build(target), queries, k, reach)
    ref_d, ref_i = cKDTree(target).query(queries, k=k, distance_upper_bound=reach)
    ref_d, ref_i = ref_d.reshape(len(queries), k), ref_i.reshape(len(queries), k)
    np.testing.assert_array_equal(np.isfinite(d), np.isfinite(ref_d))
    np.testing.assert_allclose(d[np.isfinite(d)], ref_d[np.isfinite(ref_d)], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(i, ref_i)  # random points: no exact ties
    if reach < 0.01:
        assert np.isinf(d).any() and np.isfinite(d).any()  # both outcomes occur


@needs_numba
@pytest.mark.parametrize("cell", [None, 0.004, 0.5, 10.0])
def test_nearest_exact_for_any_cell_size(cell):
    """The cell size changes the speed, never the answer (queries far outside the box too)."""
    target, queries = _clouds(2)
    d = knn(PointGrid.build(target, cell=cell), queries)[0][:, 0]
    np.testing.assert_allclose(d, cKDTree(target).query(queries)[0], rtol=0, atol=1e-12)


def test_nearest_without_numba_is_the_kdtree(monkeypatch):
    target, queries = _clouds(3)
    monkeypatch.setattr(grid, "have_numba", lambda: False)
    g = PointGrid.build(target)  # built by numpy alone
    np.testing.assert_array_equal(nearest(queries, g), cKDTree(target).query(queries)[0])
    np.testing.assert_array_equal(g.points, target[g.order])


@pytest.mark.parametrize("numba", [True, False])
def test_grid_layout(numba, monkeypatch):
    """Every point sits in the cell that ``starts`` says, the sort is stable, and the numba
    and numpy builds agree."""
    if numba and not have_numba():
        pytest.skip("numba is not installed")
    monkeypatch.setattr(grid, "have_numba", lambda: numba)
    target, _ = _clouds(4)
    target = np.concatenate([target, target[:50]])  # duplicates: a stable sort keeps their order
    g = PointGrid.build(target, cell=0.05)
    np.testing.assert_array_equal(g.points, target[g.order])
    cells = np.minimum(np.floor((target - target.min(0)) / g.cell).astype(int), g.dims - 1)
    keys = (cells[:, 0] * g.dims[1] + cells[:, 1]) * g.dims[2] + cells[:, 2]
    np.testing.assert_array_equal(g.order, np.argsort(keys, kind="stable"))
    np.testing.assert_array_equal(np.diff(g.starts), np.bincount(keys, minlength=np.prod(g.dims)))
    assert g.starts[-1] == len(target)


def test_grid_rejects_bad_points():
    with pytest.raises(ValueError, match="finite"):
        PointGrid.build(np.array([[0.0, 0, 0], [np.nan, 0, 0]]))
    with pytest.raises(ValueError, match=r"\(M >= 1, 3\)"):
        PointGrid.build(np.zeros((0, 3)))


@needs_numba
def test_single_point_and_far_queries():
    g = PointGrid.build(np.array([[1.0, 2.0, 3.0]]))
    q = np.array([[1.0, 2.0, 3.0], [100.0, -50.0, 7.0]])
    d, i = knn(g, q, k=2)
    np.testing.assert_allclose(d[:, 0], np.linalg.norm(q - (1.0, 2.0, 3.0), axis=1))
    np.testing.assert_array_equal(i, [[0, 1], [0, 1]])  # the second: missing (index M = 1)
    assert np.isinf(d[:, 1]).all()
