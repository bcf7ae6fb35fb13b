"""The EMD's auction assignment (:func:`mirascene.evaluate.kernels.assignment`) against
``scipy.optimize.linear_sum_assignment``: the same optimal cost on point sets of every shape
that makes assignments hard (ties, collapsed sets, far-apart sets, tiny scales), always a
permutation; and the EMD without numba is scipy's."""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from mirascene.evaluate import grid
from mirascene.evaluate.grid import have_numba
from mirascene.evaluate.metrics import earth_movers_distance

needs_numba = pytest.mark.skipif(not have_numba(), reason="numba is not installed")


def _cases(n, rng):
    lattice = np.stack(np.meshgrid(*[np.arange(6.0)] * 3), -1).reshape(-1, 3)
    line = np.c_[np.linspace(0, 1, n), np.zeros((n, 2))]
    a = rng.random((n, 3))
    return {
        "uniform": (a, rng.random((n, 3))),
        "identical": (a, a[::-1].copy()),
        "shifted": (a, a + 0.3),
        "half collapsed": (np.r_[np.zeros((n // 2, 3)), rng.random((n - n // 2, 3))], a),
        "one point": (np.zeros((n, 3)), a),
        "lattice ties": (lattice[rng.choice(216, n)], lattice[rng.choice(216, n)] + 0.5),
        "far apart": (a, 0.1 * rng.random((n, 3)) + 100.0),
        "tiny scale": (1e-6 * a, 1e-6 * rng.random((n, 3))),
        "reversed line": (line, line[::-1] + 1e-3),
    }


@needs_numba
@pytest.mark.parametrize("n", [2, 3, 17, 160])
def test_auction_finds_the_optimal_cost(n):
    rng = np.random.default_rng(n)
    assign = grid.kernels().assignment
    for name, (a, b) in _cases(n, rng).items():
        cost = cdist(a, b)
        cols = assign(cost)
        assert np.array_equal(np.sort(cols), np.arange(n)), name
        rows, opt = linear_sum_assignment(cost)
        best = cost[rows, opt].sum()
        got = cost[np.arange(n), cols].sum()
        # epsilon-complementary slackness bound: within n * 1e-12 * max(cost)
        assert best - 1e-9 * cost.max() <= got <= best + n * 1e-12 * cost.max() + 1e-12, name


@needs_numba
def test_auction_on_random_costs_and_trivial_sizes():
    rng = np.random.default_rng(7)
    assign = grid.kernels().assignment
    for _ in range(30):
        n = int(rng.integers(1, 40))
        ties = rng.random() < 0.5
        cost = rng.integers(0, 4, (n, n)).astype(float) if ties else rng.random((n, n))
        cols = assign(cost)
        rows, opt = linear_sum_assignment(cost)
        assert np.array_equal(np.sort(cols), np.arange(n))
        assert cost[np.arange(n), cols].sum() == pytest.approx(cost[rows, opt].sum(), abs=1e-9)
    assert assign(np.zeros((5, 5))).tolist() == [0, 1, 2, 3, 4]  # all equal: identity
    assert assign(np.ones((1, 1))).tolist() == [0]


def test_emd_without_numba_is_scipys_assignment(monkeypatch):
    rng = np.random.default_rng(8)
    a, b = rng.random((200, 3)), rng.random((200, 3)) + 0.1
    fast = earth_movers_distance(a, b)
    monkeypatch.setattr(grid, "have_numba", lambda: False)
    cost = cdist(a, b)
    rows, cols = linear_sum_assignment(cost)
    assert earth_movers_distance(a, b) == cost[rows, cols].mean()
    assert fast == pytest.approx(cost[rows, cols].mean(), rel=1e-12)
