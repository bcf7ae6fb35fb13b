"""Fast point reductions against the plain NumPy expressions they replace."""

import numpy as np
import pytest

from mirascene.geometry.points import (
    column_extent,
    column_mean,
    finite_rows,
    quantiles,
    row_norms,
    row_sqnorms,
)


@pytest.mark.parametrize("n", [1, 2, 7, 3001])
def test_reductions_match_numpy(n):
    rng = np.random.default_rng(n)
    x = rng.standard_normal((n, 3)) * 10
    np.testing.assert_allclose(row_sqnorms(x), (x * x).sum(1), rtol=1e-12)
    np.testing.assert_allclose(row_norms(x), np.linalg.norm(x, axis=1), rtol=1e-12)
    np.testing.assert_allclose(column_mean(x), x.mean(0), rtol=1e-10, atol=1e-12)
    lo, hi = column_extent(x)
    np.testing.assert_array_equal(lo, x.min(0))
    np.testing.assert_array_equal(hi, x.max(0))
    r = np.abs(x[:, 0])
    qs = (0.0, 0.1, 0.5, 0.9, 0.99, 1.0)
    np.testing.assert_allclose(quantiles(r, qs), np.quantile(r, qs), rtol=1e-12)


def test_column_extent_batched():
    x = np.random.default_rng(0).standard_normal((4, 2, 50, 3))
    lo, hi = column_extent(x)
    np.testing.assert_array_equal(lo, x.min(-2))
    np.testing.assert_array_equal(hi, x.max(-2))


def test_finite_rows():
    x = np.ones((5, 3))
    x[1, 0], x[2, 2], x[3, 1] = np.nan, np.inf, -np.inf
    x[4] = 1e308  # large but finite: no overflow
    np.testing.assert_array_equal(finite_rows(x), np.isfinite(x).all(1))
