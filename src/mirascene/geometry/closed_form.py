"""Closed-form least-squares similarity transforms, batched.

``umeyama`` is the general weighted solver (Umeyama, "Least-squares estimation of transformation
parameters between two point patterns", TPAMI 1991). ``horn_similarity`` computes the same
optimum for many small unweighted sets at once, the RANSAC hypotheses, without a LAPACK call
per set: the rotation is the top eigenvector of Horn's 4 x 4 quaternion matrix (Horn, "Closed-
form solution of absolute orientation using unit quaternions", JOSA A 1987), its eigenvalue found
by Newton's method on the characteristic quartic (Theobald, "Rapid calculation of RMSDs using a
quaternion-based characteristic polynomial", Acta Cryst. A 2005), the eigenvector read off the
adjugate of ``N - lambda I``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SimilarityBatch:
    """A batch of similarity transforms ``(...)`` from :func:`umeyama`."""

    scale: np.ndarray
    """``(...)``, positive where not degenerate."""
    rotation: np.ndarray
    """``(..., 3, 3)``, ``det = +1``."""
    translation: np.ndarray
    """``(..., 3)``."""
    degenerate: np.ndarray
    """``(...)`` bool: the pairs do not determine the transform (collinear, coincident or
    zero-weight points); such entries hold the identity."""


def umeyama(
    src: np.ndarray,
    dst: np.ndarray,
    weights: np.ndarray | None = None,
    rank_tol: float = 1e-9,
) -> SimilarityBatch:
    """Weighted least-squares similarity ``argmin sum_i w_i ||dst_i - (s R src_i + t)||^2``.

    Batched over leading dimensions: ``src, dst (..., N, 3)``, ``weights (..., N)``.
    With weighted means ``mu``, centred points ``x, y``, ``sigma^2 = sum w |x|^2 / W`` and
    ``Sigma = sum w y x^T / W = U D V^T``: ``R = U S V^T`` with ``S = diag(1, 1, det(U) det(V))``
    (never a reflection), ``s = tr(D S) / sigma^2``, ``t = mu_y - s R mu_x`` (Umeyama 1991,
    eqs. 40-42). A batch entry is degenerate when the second singular value of ``Sigma`` is
    below ``rank_tol`` times the first (the rotation is then not determined).
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if weights is None:
        w = np.ones(src.shape[:-1])
    else:
        w = np.asarray(weights, dtype=np.float64)
    total = w.sum(-1)
    safe_total = np.where(total > 0, total, 1.0)
    wn = (w / safe_total[..., None])[..., None, :]  # (..., 1, N), sums to one
    mu_s = (wn @ src)[..., 0, :]
    mu_d = (wn @ dst)[..., 0, :]
    xs = src - mu_s[..., None, :]
    xd = dst - mu_d[..., None, :]
    var_s = (wn @ (xs * xs))[..., 0, :].sum(-1)
    cov = np.swapaxes(xd * wn[..., 0, :, None], -1, -2) @ xs  # sum_i w_i y_i x_i^T / W
    return similarity_from_moments(total, mu_s, mu_d, var_s, cov, rank_tol)


def similarity_from_moments(
    total: np.ndarray,
    mu_s: np.ndarray,
    mu_d: np.ndarray,
    var_s: np.ndarray,
    cov: np.ndarray,
    rank_tol: float = 1e-9,
) -> SimilarityBatch:
    """:func:`umeyama`'s solution from the weighted moments of the pairs: ``total (...)``
    ``= W``, means ``mu_s, mu_d (..., 3)``, ``var_s (...) = sum w |x|^2 / W`` and
    ``cov (..., 3, 3) = sum w y x^T / W`` of the centred points (callers that accumulate the
    moments in one pass, such as the ICP kernel, skip the point arrays)."""
    total, mu_s, mu_d, var_s, cov = (
        np.asarray(x, dtype=np.float64) for x in (total, mu_s, mu_d, var_s, cov)
    )
    finite = np.isfinite(cov).all((-1, -2)) & np.isfinite(var_s)
    cov = np.where(finite[..., None, None], cov, 0.0)  # NaN / inf input: degenerate, no LinAlgError
    u, d, vt = np.linalg.svd(cov)
    sign = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    sign = np.where(sign == 0, 1.0, sign)
    u = u * np.stack([np.ones_like(sign), np.ones_like(sign), sign], axis=-1)[..., None, :]
    rot = u @ vt
    trace = d[..., 0] + d[..., 1] + sign * d[..., 2]
    degenerate = ~finite | (total <= 0) | ~(var_s > 0) | ~(d[..., 1] > rank_tol * d[..., 0])
    degenerate |= ~np.isfinite(trace) | ~(trace > 0)
    scale = np.where(degenerate, 1.0, trace / np.where(var_s > 0, var_s, 1.0))
    rot = np.where(degenerate[..., None, None], np.eye(3), rot)
    trans = mu_d - scale[..., None] * (rot @ mu_s[..., None])[..., 0]
    trans = np.where(degenerate[..., None], 0.0, trans)
    return SimilarityBatch(scale, rot, trans, degenerate)


def horn_similarity(
    src: np.ndarray, dst: np.ndarray, rank_tol: float = 1e-4, max_newton: int = 60
) -> SimilarityBatch:
    """Unweighted least-squares similarities of ``K`` small sets, ``src, dst (K, m, 3)``.

    With ``S = sum_i x_i y_i^T / m`` of the centred sets (``x`` source, ``y`` target), Horn's
    symmetric ``N (4, 4)`` has largest eigenvalue ``lambda = max_R tr(R S^T) = tr(D S)`` of
    :func:`umeyama`, reached at the unit quaternion of ``R``; then ``s = lambda / sigma_x^2``
    and ``t = mu_y - s R mu_x``. ``lambda`` is the largest root of
    ``p(l) = l^4 - 2 ||S||_F^2 l^2 - 8 det(S) l + det(N)``, found by Newton's method from the
    upper bound ``sqrt(3) ||S||_F``, where ``p`` is convex and increasing, so the iteration
    descends monotonically onto it. A set is degenerate when the adjugate, of norm
    ``8 (s_2 + s_3')(s_1 + s_3')(s_1 + s_2) |q|``, is below ``8 rank_tol ||S||_F^3``
    (the rotation is not determined).
    """
    k, m = src.shape[0], src.shape[1]
    mu_s = np.einsum("kni->ki", src) / m
    mu_d = np.einsum("kni->ki", dst) / m
    xs, xd = src - mu_s[:, None, :], dst - mu_d[:, None, :]
    var_s = np.einsum("kni,kni->k", xs, xs) / m
    s = (np.swapaxes(xs, 1, 2) @ xd / m).reshape(k, 9).T  # (9, K): s[3 a + b] = sum x_a y_b / m
    n = _HORN @ s  # (16, K): Horn's N, row-major
    fro2 = (s * s).sum(0)
    det_s = (
        s[0] * (s[4] * s[8] - s[5] * s[7])
        - s[1] * (s[3] * s[8] - s[5] * s[6])
        + s[2] * (s[3] * s[7] - s[4] * s[6])
    )
    c2, c1, c0 = -2.0 * fro2, -8.0 * det_s, _det4(_minors(n))
    lam = np.sqrt(3.0 * fro2)
    with np.errstate(divide="ignore", invalid="ignore"):  # all-zero sets: NaN, degenerate
        for _ in range(max_newton):
            l2 = lam * lam
            step = ((l2 + c2) * l2 + c1 * lam + c0) / ((4.0 * l2 + 2.0 * c2) * lam + c1)
            lam = lam - step
            if not (np.abs(step) > 1e-13 * lam).any():  # NaN counts as converged
                break
    n[::5] -= lam  # the diagonal: n - lambda I
    adj = _adjugate(n).reshape(4, 4, k)
    col2 = (adj * adj).sum(0)  # squared norms of the 4 columns, (4, K)
    best = np.argmax(col2, axis=0)
    q = adj[:, best, np.arange(k)]  # (4, K)
    qn2 = col2[best, np.arange(k)]
    degenerate = ~(qn2 > (8.0 * rank_tol) ** 2 * fro2**3) | ~(var_s > 0) | ~(lam > 0)
    q = np.where(degenerate, np.array([[1.0], [0.0], [0.0], [0.0]]), q)
    rot = (_QUAT @ (q[:, None] * q[None, :]).reshape(16, k) / (q * q).sum(0)).T.reshape(k, 3, 3)
    scale = np.where(degenerate, 1.0, lam / np.where(var_s > 0, var_s, 1.0))
    trans = mu_d - scale[:, None] * (rot @ mu_s[:, :, None])[:, :, 0]
    trans = np.where(degenerate[:, None], 0.0, trans)
    return SimilarityBatch(scale, rot, trans, degenerate)


def _horn_matrix() -> np.ndarray:
    """``(16, 9)``: Horn's ``N`` (row-major) from ``S`` (row-major), ``N = L vec(S)``."""
    xx, xy, xz, yx, yy, yz, zx, zy, zz = np.eye(9)
    n = [
        [xx + yy + zz, yz - zy, zx - xz, xy - yx],
        [yz - zy, xx - yy - zz, xy + yx, zx + xz],
        [zx - xz, xy + yx, -xx + yy - zz, yz + zy],
        [xy - yx, zx + xz, yz + zy, -xx - yy + zz],
    ]
    return np.array([entry for row in n for entry in row])


def _quaternion_matrix() -> np.ndarray:
    """``(9, 16)``: ``vec(R) |q|^2 = Q vec(q q^T)`` for ``q = (w, x, y, z)`` (row-major), the
    rotation of :func:`mirascene.geometry.transforms.quaternion_to_matrix` times ``|q|^2``."""
    e = {(i, j): np.eye(16)[4 * i + j] for i in range(4) for j in range(4)}
    w, x, y, z = range(4)
    sq = e[w, w] + e[x, x] + e[y, y] + e[z, z]
    rows = [
        sq - 2 * (e[y, y] + e[z, z]),
        2 * (e[x, y] - e[w, z]),
        2 * (e[x, z] + e[w, y]),
        2 * (e[x, y] + e[w, z]),
        sq - 2 * (e[x, x] + e[z, z]),
        2 * (e[y, z] - e[w, x]),
        2 * (e[x, z] - e[w, y]),
        2 * (e[y, z] + e[w, x]),
        sq - 2 * (e[x, x] + e[y, y]),
    ]
    return np.array(rows)


_HORN = _horn_matrix()
_QUAT = _quaternion_matrix()


# Index tables of the 4 x 4 adjugate by Laplace expansion along row pairs (0, 1) and (2, 3):
# the 2 x 2 minors s_p of rows (0, 1) and c_p of rows (2, 3) over column pairs PAIRS, then
# adj[i, j] = sum of three signed products of an entry and a minor.
_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
_MINOR_IDX = np.array(
    [
        [4 * r0 + i, 4 * r1 + j, 4 * r1 + i, 4 * r0 + j]
        for r0, r1 in ((0, 1), (2, 3))
        for i, j in _PAIRS
    ]
)  # (12, 4): minor = a[p] a[q] - a[r] a[s]; rows 0-5 are s_0..s_5, rows 6-11 are c_0..c_5
_S, _C = range(6), range(6, 12)
_ADJ = [  # (entry row, entry col, minor index, sign) x 3 for each adj[i, j], row-major
    [(1, 1, _C[5], 1), (1, 2, _C[4], -1), (1, 3, _C[3], 1)],
    [(0, 1, _C[5], -1), (0, 2, _C[4], 1), (0, 3, _C[3], -1)],
    [(3, 1, _S[5], 1), (3, 2, _S[4], -1), (3, 3, _S[3], 1)],
    [(2, 1, _S[5], -1), (2, 2, _S[4], 1), (2, 3, _S[3], -1)],
    [(1, 0, _C[5], -1), (1, 2, _C[2], 1), (1, 3, _C[1], -1)],
    [(0, 0, _C[5], 1), (0, 2, _C[2], -1), (0, 3, _C[1], 1)],
    [(3, 0, _S[5], -1), (3, 2, _S[2], 1), (3, 3, _S[1], -1)],
    [(2, 0, _S[5], 1), (2, 2, _S[2], -1), (2, 3, _S[1], 1)],
    [(1, 0, _C[4], 1), (1, 1, _C[2], -1), (1, 3, _C[0], 1)],
    [(0, 0, _C[4], -1), (0, 1, _C[2], 1), (0, 3, _C[0], -1)],
    [(3, 0, _S[4], 1), (3, 1, _S[2], -1), (3, 3, _S[0], 1)],
    [(2, 0, _S[4], -1), (2, 1, _S[2], 1), (2, 3, _S[0], -1)],
    [(1, 0, _C[3], -1), (1, 1, _C[1], 1), (1, 2, _C[0], -1)],
    [(0, 0, _C[3], 1), (0, 1, _C[1], -1), (0, 2, _C[0], 1)],
    [(3, 0, _S[3], -1), (3, 1, _S[1], 1), (3, 2, _S[0], -1)],
    [(2, 0, _S[3], 1), (2, 1, _S[1], -1), (2, 2, _S[0], 1)],
]
_ADJ_ENTRY = np.array([[4 * r + c for r, c, _, _ in row] for row in _ADJ])  # (16, 3)
_ADJ_MINOR = np.array([[m for _, _, m, _ in row] for row in _ADJ])
_ADJ_SIGN = np.array([[g for _, _, _, g in row] for row in _ADJ], dtype=np.float64)[..., None]
_DET_SIGN = np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0])[:, None]


def _minors(a: np.ndarray) -> np.ndarray:
    """``(12, K)`` 2 x 2 minors of ``a (16, K)`` (a flattened 4 x 4 per column)."""
    p, q, r, s = (a[_MINOR_IDX[:, i]] for i in range(4))
    return p * q - r * s


def _det4(minors: np.ndarray) -> np.ndarray:
    """``det = s0 c5 - s1 c4 + s2 c3 + s3 c2 - s4 c1 + s5 c0`` from :func:`_minors`."""
    return (_DET_SIGN * minors[:6] * minors[11:5:-1]).sum(0)


def _adjugate(a: np.ndarray) -> np.ndarray:
    """``(16, K)`` adjugate of ``a (16, K)``; for a singular ``a`` every column of the
    adjugate lies in its null space."""
    return (_ADJ_SIGN * a[_ADJ_ENTRY] * _minors(a)[_ADJ_MINOR]).sum(1)


__all__ = ["SimilarityBatch", "horn_similarity", "similarity_from_moments", "umeyama"]
