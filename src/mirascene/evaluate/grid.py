"""Exact nearest neighbours of 3D points on a uniform grid (the evaluation's spatial index).

A :class:`PointGrid` sorts the target points into cubic cells of side ``h``, chosen so that an
occupied cell holds a few points; :func:`nearest` and :func:`knn` search rings of cells around
each query, pruning cells that lie beyond the current ``k``-th distance, and stop as soon as
nothing outside the searched block can be nearer, so the answer is exact (the same distances
as ``scipy.spatial.cKDTree.query``; the same indices up to exact ties). The searches run in
numba kernels (:mod:`mirascene.evaluate.kernels`); without numba, :func:`nearest` falls back to
``cKDTree``.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy.spatial import cKDTree

from mirascene.geometry.points import column_extent

__all__ = ["PointGrid", "have_numba", "index", "knn", "nearest"]

_MAX_CELLS = 1 << 22


@cache
def have_numba() -> bool:
    """Whether numba is installed (then the grid kernels run; otherwise k-d trees do); looked
    up once (``find_spec`` takes ~60 us)."""
    return importlib.util.find_spec("numba") is not None


@cache
def kernels():
    """:mod:`mirascene.evaluate.kernels`, imported (and numba with it) on first use."""
    from mirascene.evaluate import kernels

    return kernels


@dataclass(frozen=True, eq=False)
class PointGrid:
    """Points ``(M, 3)`` sorted into a uniform grid (module docstring)."""

    points: np.ndarray
    """``(M, 3)`` float64, sorted by cell: ``points == original[order]``."""
    order: np.ndarray
    """``(M,)`` int64: the original index of each sorted point."""
    origin: np.ndarray
    """``(3,)`` corner of cell ``(0, 0, 0)``."""
    cell: float
    """Cell side ``h``."""
    dims: np.ndarray
    """``(3,)`` int64 cells per axis."""
    starts: np.ndarray
    """``(prod(dims) + 1,)`` int64: cell ``c`` holds ``points[starts[c] : starts[c + 1]]``."""

    @classmethod
    def build(cls, points: np.ndarray, cell: float | None = None, per_cell: float = 20.0):
        """Index ``points (M, 3)`` (finite, ``M >= 1``). ``cell`` defaults to the side at
        which an occupied cell holds about ``per_cell`` points (one correction of a first
        guess, assuming the points lie on surfaces); at most 4M cells."""
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
            raise ValueError(f"PointGrid needs points (M >= 1, 3), got {pts.shape}")
        if not np.isfinite(pts).all():
            raise ValueError("PointGrid needs finite points")
        lo, hi = column_extent(pts)
        extent = max(float((hi - lo).max()), 1e-12)
        if cell is None:
            guess = extent / max(np.cbrt(len(pts)), 1.0)
            dims = _dims(lo, hi, guess)
            occupied = np.count_nonzero(np.bincount(_keys(pts, lo, guess, dims)))
            cell = guess * np.sqrt(per_cell * occupied / len(pts))
        h = max(float(cell), extent * 1e-9)
        while np.prod(_dims(lo, hi, h).astype(float)) > _MAX_CELLS:
            h *= 1.25
        dims = _dims(lo, hi, h)
        order, starts = _counting_sort(_keys(pts, lo, h, dims), int(np.prod(dims)))
        return cls(np.ascontiguousarray(pts[order]), order, lo, h, dims, starts)

    def cell_order(self, points: np.ndarray) -> np.ndarray:
        """A permutation of ``points (N, 3)`` sorting them by their (clamped) cell of this
        grid: queries in this order touch memory in order."""
        pts = np.asarray(points, dtype=np.float64)
        keys = _keys(pts, self.origin, self.cell, self.dims)
        return _counting_sort(keys, int(np.prod(self.dims)))[0]

    @property
    def arrays(self) -> tuple:
        """``(points, origin, cell, dims, starts)``, the kernels' view of the grid."""
        return self.points, self.origin, self.cell, self.dims, self.starts


def _dims(lo, hi, h) -> np.ndarray:
    return (np.floor((hi - lo) / h) + 1).astype(np.int64)


def _keys(pts, lo, h, dims) -> np.ndarray:
    """Row-major index of each point's cell, clamped into the grid (NaN: cell 0)."""
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    if have_numba():
        return kernels().cell_keys(pts, np.asarray(lo, dtype=np.float64), float(h), dims)
    cells = np.nan_to_num(np.floor((pts - lo) / h), nan=0.0)
    cells = np.clip(cells, 0, dims - 1).astype(np.int64)
    return (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]


def _counting_sort(keys: np.ndarray, cells: int) -> tuple[np.ndarray, np.ndarray]:
    if have_numba():
        return kernels().counting_sort(keys, cells)
    order = np.argsort(keys, kind="stable")
    starts = np.concatenate([[0], np.cumsum(np.bincount(keys, minlength=cells))])
    return order, starts.astype(np.int64)


def knn(grid: PointGrid, queries: np.ndarray, k: int = 1, reach: float = np.inf):
    """``(dist, idx)``, each ``(N, k)``: the ``k`` nearest grid points to each query within
    ``reach`` (strictly), ascending; ``inf`` and ``M`` past the ones found (``cKDTree.query``'s
    conventions with ``distance_upper_bound``). Indices refer to the original points."""
    q = np.ascontiguousarray(queries, dtype=np.float64).reshape(-1, 3)
    k = int(k)
    if k < 1:
        raise ValueError(f"knn needs k >= 1, got {k}")
    order = grid.cell_order(q)
    dist, idx = np.empty((len(q), k)), np.empty((len(q), k), dtype=np.int64)
    kernels().knn(q[order], *grid.arrays, k, float(reach), dist, idx)
    out_d, out_i = np.empty_like(dist), np.empty_like(idx)
    out_d[order], out_i[order] = dist, idx
    m = len(grid.order)
    return out_d, np.where(out_i < m, grid.order[np.minimum(out_i, m - 1)], m)


def index(points: np.ndarray) -> PointGrid | cKDTree:
    """The index of ``points (M, 3)`` that :func:`nearest` searches: a :class:`PointGrid` with
    numba, a ``cKDTree`` without (build it once for many queries)."""
    pts = np.asarray(points, dtype=np.float64)
    return PointGrid.build(pts) if have_numba() else cKDTree(pts)


def nearest(queries: np.ndarray, points: np.ndarray | PointGrid | cKDTree) -> np.ndarray:
    """``(N,)`` distance from each of ``queries (N, 3)`` to its nearest of ``points (M, 3)``
    (or an :func:`index` of them): on the grid with numba, by ``cKDTree`` without."""
    if isinstance(points, cKDTree):
        return points.query(np.asarray(queries, dtype=np.float64))[0]
    if not have_numba():
        pts = points.points if isinstance(points, PointGrid) else points
        return cKDTree(pts).query(np.asarray(queries, dtype=np.float64))[0]
    grid = points if isinstance(points, PointGrid) else PointGrid.build(points)
    return knn(grid, queries)[0][:, 0]
