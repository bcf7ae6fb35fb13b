"""Nearest-neighbour correspondences of a moving point set, exact, with few k-d tree queries.

ICP queries the nearest target point of every source point in every iteration, although most
points move by a small fraction of the sample spacing once the fit is close. A
:class:`NearestCache` queries each point's ``k`` nearest targets once and re-queries a point
only when the triangle inequality can no longer vouch for its cached candidates:

    a query at reference position ``p`` keeps the ``k`` nearest targets within
    ``reach = margin * max_distance`` and ``d_k``, the distance of the last of them (``reach``,
    a lower bound, when fewer are found). After ``p`` moves to ``p'``, ``delta = |p' - p|``,
    every target outside the candidates lies at ``>= d_k - delta`` from ``p'``; so when the
    nearest candidate ``c`` has ``|p' - c| < d_k - delta``, ``c`` is the nearest target of
    ``p'``; and a point without candidates has nothing within ``max_distance`` of ``p'`` while
    ``reach - delta > max_distance``.

The correspondences are those of a fresh query of every point, up to exact distance ties. The
per-iteration check runs in a numba kernel (numba is a dependency of the package; where it
cannot be installed the cache queries every point every time: a numpy check is slower than
that, and is kept as the kernel's reference in the tests).
"""

from __future__ import annotations

import importlib.util
from functools import cache

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["NearestCache", "have_numba"]


def have_numba() -> bool:
    """Whether numba is installed (then :class:`NearestCache` caches candidates)."""
    return importlib.util.find_spec("numba") is not None


def _check_numpy(points, ref, target, cand, dk, reach, max_distance):
    """``(near, best, stale)`` per point: the distance to and the index of its nearest cached
    candidate (``inf`` and ``-1`` without one), and whether it must be queried again (the
    vectorised reference of :func:`_check_loop`)."""
    d = np.linalg.norm(points[:, None] - target[cand], axis=2)  # row n of target: inf
    j = d.argmin(1)
    rows = np.arange(len(points))
    near, best = d[rows, j], cand[rows, j]
    delta = np.linalg.norm(points - ref, axis=1)
    found = np.isfinite(near)
    kept = np.where(found, near < dk - delta, reach - delta > max_distance)
    return near, np.where(found, best, -1), ~kept


def _check_loop(points, ref, target, cand, dk, reach, max_distance):
    """:func:`_check_numpy` as loops, for numba (the candidates of a point are sorted by
    distance, missing ones, index ``M``, last)."""
    n, k = cand.shape
    m = target.shape[0] - 1  # the last row is the "no candidate" sentinel
    near = np.empty(n)
    best = np.empty(n, dtype=np.int64)
    stale = np.empty(n, dtype=np.bool_)
    for i in range(n):
        bd, bj = np.inf, -1
        for j in range(k):
            c = cand[i, j]
            if c >= m:
                break
            d = 0.0
            for a in range(3):
                x = points[i, a] - target[c, a]
                d += x * x
            if d < bd:
                bd, bj = d, c
        delta = 0.0
        for a in range(3):
            x = points[i, a] - ref[i, a]
            delta += x * x
        delta = np.sqrt(delta)
        if bj >= 0:
            bd = np.sqrt(bd)
            stale[i] = not bd < dk[i] - delta
        else:
            stale[i] = not reach - delta > max_distance
        near[i], best[i] = bd, bj
    return near, best, stale


@cache
def _check_fast():
    """:func:`_check_loop` compiled by numba (imported on first use: it takes ~0.5 s)."""
    import numba

    return numba.njit(cache=True, nogil=True)(_check_loop)


class NearestCache:
    """Nearest targets within ``max_distance`` of a point set that moves between calls of
    :meth:`update` (module docstring).

    Args:
        tree: a k-d tree of ``target (M, 3)``.
        target: the target points, in the tree's order.
        max_distance: correspondence radius.
        k: cached candidates per point.
        margin: ``reach / max_distance`` of the queries (> 1).
        compiled: cache candidates, checked by the numba kernel (default: when numba is
            installed); False: a fresh ``k = 1`` query of every point on every call.
    """

    def __init__(
        self,
        tree: cKDTree,
        target,
        max_distance: float,
        k: int = 8,
        margin=1.5,
        compiled: bool | None = None,
    ):
        if not (k >= 1 and margin > 1):
            raise ValueError(f"need k >= 1 and margin > 1, got {k} and {margin}")
        self.tree, self.k = tree, int(k)
        target = np.asarray(target, dtype=np.float64)
        self.target = np.concatenate([target, np.full((1, 3), np.inf)])  # row M: no candidate
        self.max_distance, self.reach = float(max_distance), float(margin * max_distance)
        self.compiled = have_numba() if compiled is None else bool(compiled)
        if self.compiled and not have_numba():
            raise RuntimeError("NearestCache(compiled=True) needs numba (pip install numba)")
        self._check = _check_fast() if self.compiled else None
        self.ref = self.cand = self.dk = None
        self.queried = 0
        """Points queried so far (a fresh query per iteration would query all each time)."""

    def _query(self, points: np.ndarray):
        self.queried += len(points)
        dist, idx = self.tree.query(points, k=self.k, distance_upper_bound=self.reach)
        dist, idx = dist.reshape(len(points), self.k), idx.reshape(len(points), self.k)
        return dist, idx, np.minimum(dist[:, -1], self.reach)

    def update(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(sel, idx, dist)`` for ``points (N, 3)``: the indices of the points with a target
        within ``max_distance``, their nearest targets' indices and distances. A call with
        another number of points than the last starts afresh."""
        points = np.ascontiguousarray(points, dtype=np.float64)
        if not self.compiled:
            self.queried += len(points)
            near, best = self.tree.query(points, distance_upper_bound=self.max_distance)
            sel = np.flatnonzero(np.isfinite(near))
            return sel, best[sel], near[sel]
        if self.ref is None or len(points) != len(self.ref):
            self.ref = points.copy()
            dist, self.cand, self.dk = self._query(points)
            near, best = dist[:, 0], self.cand[:, 0]
        else:
            near, best, stale = self._check(
                points, self.ref, self.target, self.cand, self.dk, self.reach, self.max_distance
            )
            stale = np.flatnonzero(stale)
            if len(stale):
                self.ref[stale] = points[stale]
                dist, self.cand[stale], self.dk[stale] = self._query(points[stale])
                near[stale], best[stale] = dist[:, 0], self.cand[stale, 0]
        sel = np.flatnonzero(near < self.max_distance)
        return sel, best[sel], near[sel]
