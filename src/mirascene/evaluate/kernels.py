"""numba kernels of the evaluation: exact nearest neighbours on a uniform grid, one ICP
correspondence pass with its least-squares moments, and the EMD's assignment.

Imported on first use by :mod:`mirascene.evaluate.grid` and :mod:`mirascene.evaluate.icp`
(``import numba`` takes ~0.5 s, and each kernel compiles once per machine into numba's cache).
Their plain references, against which the tests check them, are ``scipy.spatial.cKDTree``
queries, the numpy ICP step of :mod:`mirascene.evaluate.icp` and
``scipy.optimize.linear_sum_assignment``.

Grid layout (:class:`mirascene.evaluate.grid.PointGrid`): ``points (M, 3)`` sorted by cell,
cell ``(i, j, l)`` of side ``h`` at ``origin + h (i, j, l)`` holding
``points[starts[c] : starts[c + 1]]`` for ``c = (i dims_1 + j) dims_2 + l``.

Moments of a pass (``moments (61,)``, :data:`mirascene.evaluate.icp.MOMENTS`): ``[0]``
correspondences, ``[1]`` sum of their squared distances; point-to-point: ``[2:5]`` sum p,
``[5:8]`` sum q, ``[8:17]`` sum ``p_a q_b`` at ``3 a + b``, ``[17]`` sum ``|p|^2``;
point-to-plane: ``[18]`` correspondences with a normal, ``[19:55]`` ``J^T W J`` (6 x 6,
row-major), ``[55:61]`` ``-J^T W r``.
"""

from __future__ import annotations

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True)


@_jit
def _cell(x, origin, h, dim):
    """The cell index of coordinate ``x`` along one axis, clamped into ``[0, dim)``."""
    f = (x - origin) / h
    if not f >= 0.0:  # also NaN
        return 0
    if f >= dim:
        return dim - 1
    return int(f)


@_jit
def _gap2(x, lo, h):
    """Squared distance from coordinate ``x`` to the slab ``[lo, lo + h]``."""
    if x < lo:
        return (lo - x) * (lo - x)
    hi = lo + h
    if x > hi:
        return (x - hi) * (x - hi)
    return 0.0


@_jit
def _insert(bd, bi, found, k, d, j):
    """Insert ``(d, j)`` into the ascending top-``k`` lists holding ``found``; returns the new
    count (the caller has checked ``d`` against the current ``k``-th distance)."""
    pos = found if found < k else k - 1
    while pos > 0 and bd[pos - 1] > d:
        bd[pos] = bd[pos - 1]
        bi[pos] = bi[pos - 1]
        pos -= 1
    bd[pos] = d
    bi[pos] = j
    return found + 1 if found < k else k


@_jit
def _seeded(seeds, row, j):
    for s in range(seeds.shape[1]):
        if seeds[row, s] == j:
            return True
    return False


@_jit
def knn_point(q0, q1, q2, pts, origin, h, dims, starts, k, reach2, bd, bi, seeds, row):
    """The ``k`` nearest of ``pts`` to ``q`` at squared distance ``< reach2``: their squared
    distances ascending in ``bd[:k]`` and indices in ``bi[:k]`` (``inf`` and ``M`` past the
    found ones); returns how many were found.

    ``seeds[row]``: indices of points to start from (``M`` entries ignored), e.g. a neighbour's
    answer or a cached one: the search then prunes with their distances from the start.
    Rings of cells of Chebyshev radius ``r = 0, 1, ...`` around ``q``'s (clamped) cell are
    searched, each cell skipped when its box lies at ``>=`` the current ``k``-th distance,
    until the faces of the searched block lie at ``>=`` it (nothing outside the block
    can be nearer) or the block covers the grid.
    """
    m = pts.shape[0]
    for j in range(k):
        bd[j] = np.inf
        bi[j] = m
    found = 0
    worst = reach2
    ns = 0
    for s in range(seeds.shape[1]):
        j = seeds[row, s]
        if j >= m:
            continue
        ns += 1
        d0, d1, d2 = pts[j, 0] - q0, pts[j, 1] - q1, pts[j, 2] - q2
        d = d0 * d0 + d1 * d1 + d2 * d2
        if d < worst:
            found = _insert(bd, bi, found, k, d, j)
            if found == k:
                worst = bd[k - 1]
    nx, ny, nz = dims[0], dims[1], dims[2]
    o0, o1, o2 = origin[0], origin[1], origin[2]
    cx, cy, cz = _cell(q0, o0, h, nx), _cell(q1, o1, h, ny), _cell(q2, o2, h, nz)
    r = 0
    while True:
        for ix in range(max(cx - r, 0), min(cx + r, nx - 1) + 1):
            gx = _gap2(q0, o0 + ix * h, h)
            if gx >= worst:
                continue
            edge_x = ix == cx - r or ix == cx + r
            for iy in range(max(cy - r, 0), min(cy + r, ny - 1) + 1):
                gxy = gx + _gap2(q1, o1 + iy * h, h)
                if gxy >= worst:
                    continue
                edge = edge_x or iy == cy - r or iy == cy + r
                z_lo, z_hi = max(cz - r, 0), min(cz + r, nz - 1)
                iz = z_lo if edge else cz - r
                while iz <= z_hi:
                    if iz >= 0 and gxy + _gap2(q2, o2 + iz * h, h) < worst:
                        c = (ix * ny + iy) * nz + iz
                        for j in range(starts[c], starts[c + 1]):
                            d0, d1, d2 = pts[j, 0] - q0, pts[j, 1] - q1, pts[j, 2] - q2
                            d = d0 * d0 + d1 * d1 + d2 * d2
                            if d < worst and not (ns and _seeded(seeds, row, j)):
                                found = _insert(bd, bi, found, k, d, j)
                                if found == k:
                                    worst = bd[k - 1]
                    if edge:
                        iz += 1
                    elif iz == cz - r and r > 0:
                        iz = cz + r
                    else:
                        break
        lb = np.inf  # distance from q to the nearest face of the block with cells beyond it
        if cx - r > 0:
            lb = min(lb, q0 - (o0 + (cx - r) * h))
        if cx + r < nx - 1:
            lb = min(lb, o0 + (cx + r + 1) * h - q0)
        if cy - r > 0:
            lb = min(lb, q1 - (o1 + (cy - r) * h))
        if cy + r < ny - 1:
            lb = min(lb, o1 + (cy + r + 1) * h - q1)
        if cz - r > 0:
            lb = min(lb, q2 - (o2 + (cz - r) * h))
        if cz + r < nz - 1:
            lb = min(lb, o2 + (cz + r + 1) * h - q2)
        if lb == np.inf or (lb >= 0.0 and lb * lb >= worst):
            return found
        r += 1


@_jit
def knn(queries, pts, origin, h, dims, starts, k, reach, out_d, out_i):
    """:func:`knn_point` of every row of ``queries (N, 3)`` into ``out_d, out_i (N, k)``
    (distances, not squared; ``inf`` and ``M`` where fewer than ``k`` are within ``reach``);
    each query is seeded with the previous one's answer (queries in cell order are near each
    other)."""
    bd = np.empty(k)
    bi = np.empty(k, dtype=np.int64)
    seeds = np.full((1, k), pts.shape[0], dtype=np.int64)  # the previous query's answer
    reach2 = reach * reach
    for i in range(queries.shape[0]):
        knn_point(
            queries[i, 0], queries[i, 1], queries[i, 2], pts, origin, h, dims, starts, k,
            reach2, bd, bi, seeds, 0,
        )  # fmt: skip
        for j in range(k):
            out_d[i, j] = np.sqrt(bd[j])
            out_i[i, j] = bi[j]
            seeds[0, j] = bi[j]


@_jit
def icp_pass(
    src, rot, trans, pts, origin, h, dims, starts, normals,
    ref, cand, dk, fresh, reach, max_distance, plane, tukey, near, best, moments,
):  # fmt: skip
    """One ICP correspondence pass of ``src (N, 3)`` moved by ``x -> rot x + trans``.

    Each moved point ``p`` gets its nearest target within ``max_distance`` in ``near, best
    (N,)`` (``inf`` and ``-1`` without one). Its ``k = cand.shape[1]`` cached candidates (the
    ``k`` nearest within ``reach`` of the position ``ref`` they were found at, ``dk`` the
    ``k``-th distance or ``reach``) answer when the triangle inequality vouches for them:
    with ``delta = |p - ref|`` every other target lies at ``>= dk - delta`` from ``p``, so the
    nearest candidate ``c`` is the nearest target when ``|p - c| < dk - delta``, and no target
    is within ``max_distance`` when ``|p - c|`` and ``dk - delta`` are both ``>= max_distance``
    (``|p - c| = inf`` without candidates); otherwise (or with ``fresh``) the point
    is queried again, seeded with its cached candidates (with the previous point's answer on a
    ``fresh`` pass), and its cache refilled. The correspondences' moments (module docstring)
    go into ``moments``; ``plane`` selects the point-to-plane ones, with Tukey's biweight of
    width ``tukey`` when ``tukey > 0``. Returns the number of points queried.
    """
    n, k = cand.shape
    m = pts.shape[0]
    bd = np.empty(k)
    bi = np.empty(k, dtype=np.int64)
    reach2 = reach * reach
    for j in range(moments.shape[0]):
        moments[j] = 0.0
    queried = 0
    prev = np.full((1, k), m, dtype=np.int64)  # the last query's answer: a fresh query's seeds
    for i in range(n):
        s0, s1, s2 = src[i, 0], src[i, 1], src[i, 2]
        p0 = rot[0, 0] * s0 + rot[0, 1] * s1 + rot[0, 2] * s2 + trans[0]
        p1 = rot[1, 0] * s0 + rot[1, 1] * s1 + rot[1, 2] * s2 + trans[1]
        p2 = rot[2, 0] * s0 + rot[2, 1] * s1 + rot[2, 2] * s2 + trans[2]
        dist, bj, stale = np.inf, -1, fresh
        if not fresh:
            for j in range(k):
                c = cand[i, j]
                if c >= m:
                    break
                d0, d1, d2 = pts[c, 0] - p0, pts[c, 1] - p1, pts[c, 2] - p2
                d = d0 * d0 + d1 * d1 + d2 * d2
                if d < dist:
                    dist, bj = d, c
            e0, e1, e2 = p0 - ref[i, 0], p1 - ref[i, 1], p2 - ref[i, 2]
            delta = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            dist = np.sqrt(dist)  # inf without candidates (dk is then reach)
            bound = dk[i] - delta  # no other target is nearer than this
            stale = not (dist < bound or (dist >= max_distance and bound >= max_distance))
        if stale:
            queried += 1
            seeds, row = (prev, 0) if fresh else (cand, i)
            found = knn_point(
                p0, p1, p2, pts, origin, h, dims, starts, k, reach2, bd, bi, seeds, row
            )
            for j in range(k):
                cand[i, j] = bi[j]
                prev[0, j] = bi[j]
            dk[i] = np.sqrt(bd[k - 1]) if found == k else reach
            ref[i, 0], ref[i, 1], ref[i, 2] = p0, p1, p2
            dist, bj = (np.sqrt(bd[0]), bi[0]) if found > 0 else (np.inf, -1)
        if not dist < max_distance:
            near[i], best[i] = np.inf, -1
            continue
        near[i], best[i] = dist, bj
        q0, q1, q2 = pts[bj, 0], pts[bj, 1], pts[bj, 2]
        moments[0] += 1.0
        moments[1] += dist * dist
        if not plane:
            moments[2] += p0
            moments[3] += p1
            moments[4] += p2
            moments[5] += q0
            moments[6] += q1
            moments[7] += q2
            pa = (p0, p1, p2)
            qa = (q0, q1, q2)
            for a in range(3):
                for b in range(3):
                    moments[8 + 3 * a + b] += pa[a] * qa[b]
            moments[17] += p0 * p0 + p1 * p1 + p2 * p2
            continue
        n0, n1, n2 = normals[bj, 0], normals[bj, 1], normals[bj, 2]
        if abs(n0) + abs(n1) + abs(n2) == 0.0:
            continue
        res = (p0 - q0) * n0 + (p1 - q1) * n1 + (p2 - q2) * n2
        w = 1.0
        if tukey > 0.0:
            u = res / tukey
            w = (1.0 - u * u) ** 2 if abs(res) < tukey else 0.0
        jac = (p1 * n2 - p2 * n1, p2 * n0 - p0 * n2, p0 * n1 - p1 * n0, n0, n1, n2)
        moments[18] += 1.0
        for a in range(6):
            wa = w * jac[a]
            for b in range(6):
                moments[19 + 6 * a + b] += wa * jac[b]
            moments[55 + a] -= wa * res
    return queried


@_jit
def cell_keys(points, origin, h, dims):
    """``(N,)`` the row-major index of each point's (clamped) cell."""
    n = points.shape[0]
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx = _cell(points[i, 0], origin[0], h, dims[0])
        cy = _cell(points[i, 1], origin[1], h, dims[1])
        cz = _cell(points[i, 2], origin[2], h, dims[2])
        keys[i] = (cx * dims[1] + cy) * dims[2] + cz
    return keys


@_jit
def counting_sort(keys, cells):
    """``(order, starts)``: the stable permutation sorting ``keys`` (in ``[0, cells)``) and
    ``starts (cells + 1,)``, where key ``c`` occupies ``order[starts[c] : starts[c + 1]]``."""
    starts = np.zeros(cells + 1, dtype=np.int64)
    for i in range(keys.shape[0]):
        starts[keys[i] + 1] += 1
    for c in range(cells):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    order = np.empty(keys.shape[0], dtype=np.int64)
    for i in range(keys.shape[0]):
        order[fill[keys[i]]] = i
        fill[keys[i]] += 1
    return order, starts


@_jit
def assignment(cost, theta=8.0, start=1.0 / 16.0, precision=1e-12):
    """``(N,)`` column of each row of a finite ``cost (N, N)``: a minimum-cost assignment by
    Bertsekas' auction with epsilon-scaling (Bertsekas, "The auction algorithm", 1988).

    Each unassigned row ``i`` bids for the column ``j`` minimising ``cost[i, j] + price[j]``,
    raising its price by the margin over the second best plus ``eps``, and takes it from its
    previous row. A phase ends with every row assigned and epsilon-complementary slackness
    (each row within ``eps`` of its best column), so the assignment's total lies within
    ``N eps`` of the optimum; phases repeat with ``eps`` divided by ``theta``, from
    ``start * max(cost)`` down to ``precision * max(cost)``. On the EMD's 1024 x 1024 costs it
    is ~4x faster than ``linear_sum_assignment`` (``benchmarks/evaluate.py``) and finds the
    same optimum on every case of the tests.
    """
    n = cost.shape[0]
    col = np.arange(n)
    top = 0.0
    for i in range(n):
        for j in range(n):
            top = max(top, cost[i, j])
    if n < 2 or not top > 0.0:  # any permutation is optimal
        return col
    eps_final = precision * top
    eps = max(start * top, eps_final)
    price = np.zeros(n)
    owner = np.empty(n, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)  # ring buffer of the unassigned rows
    while True:
        owner[:] = -1
        queue[:] = np.arange(n)
        head, waiting = 0, n
        while waiting > 0:
            i = queue[head % n]
            head += 1
            waiting -= 1
            best, second, jb = np.inf, np.inf, -1
            for j in range(n):
                v = cost[i, j] + price[j]
                if v < second:
                    if v < best:
                        best, second, jb = v, best, j
                    else:
                        second = v
            price[jb] += second - best + eps
            prev = owner[jb]
            owner[jb] = i
            col[i] = jb
            if prev >= 0:
                queue[(head + waiting) % n] = prev
                waiting += 1
        if eps <= eps_final:
            return col
        eps = max(eps / theta, eps_final)
