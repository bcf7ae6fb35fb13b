"""Reductions over ``(N, 3)`` point arrays, written for speed.

NumPy reduces a C-ordered ``(N, 3)`` array along either axis through its generic machinery,
with a 3-element inner loop; these helpers use matrix products, ``einsum`` and column views
instead, which run several times faster on the sizes the alignment sees (thousands of points).
Each returns exactly what its docstring's plain NumPy expression returns.
"""

from __future__ import annotations

import numpy as np


def finite_rows(x: np.ndarray) -> np.ndarray:
    """``(...)`` bool, ``np.isfinite(x).all(-1)`` for ``x (..., 3)``."""
    f = np.isfinite(x)
    return f[..., 0] & f[..., 1] & f[..., 2]


def row_sqnorms(x: np.ndarray) -> np.ndarray:
    """``(N,)``, ``(x * x).sum(1)``."""
    return np.einsum("ij,ij->i", x, x)


def row_norms(x: np.ndarray) -> np.ndarray:
    """``(N,)``, ``np.linalg.norm(x, axis=1)``."""
    return np.sqrt(row_sqnorms(x))


def column_mean(x: np.ndarray) -> np.ndarray:
    """``(3,)``, ``x.mean(0)``."""
    return np.ones(len(x)) @ x / len(x)


def column_extent(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(x.min(-2), x.max(-2))`` for ``x (..., N, 3)``: each ``(..., 3)``."""
    planar = np.ascontiguousarray(np.moveaxis(x, -1, 0))  # (3, ..., N)
    return np.moveaxis(planar.min(-1), 0, -1), np.moveaxis(planar.max(-1), 0, -1)


def quantiles(x: np.ndarray, qs: tuple[float, ...]) -> np.ndarray:
    """``np.quantile(x, qs)`` (linear interpolation) for a 1-D ``x``, by one partition."""
    n = len(x)
    pos = np.asarray(qs, dtype=np.float64) * (n - 1)
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, n - 1)
    part = np.partition(x, np.unique(np.concatenate([lo, hi])))
    return part[lo] + (pos - lo) * (part[hi] - part[lo])


__all__ = ["column_extent", "column_mean", "finite_rows", "quantiles", "row_norms", "row_sqnorms"]
