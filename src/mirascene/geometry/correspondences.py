"""Valid correspondences ``C(u) <-> P(u)`` of each object (stage ``correspond``).

For object ``k`` with mask ``M_k``, full-image CCM ``C_k`` and scene PCM ``P`` (depth ``d = -Z``):

    Omega_k = {u : M_k(u), C_k(u) valid, P(u) valid, ||C_k(u)||_2 > tau_origin}

then pixels near depth discontinuities are dropped with the relative depth range

    rho_u = (d_max^(r) - d_min^(r)) / (|d_mean^(r)| + eps)

over the ``(2r+1)^2`` window of ``u``; pixels with ``rho > tau_edge`` are depth edges, the edge
mask is dilated, and if that would remove more than ``max_edge_removal`` of ``Omega_k`` the
threshold is relaxed (``tau_edge * f`` for each ``f`` of ``edge_relax_factors``) and finally the
filter is disabled.

Reference: paper, Appendix "Robust Geometric Alignment", paragraphs "Valid correspondence
extraction" and "Depth-edge filtering"; hyperparameters in
:class:`mirascene.geometry.config.CorrespondenceConfig`.
"""

from __future__ import annotations

import numpy as np

from mirascene.geometry.config import CorrespondenceConfig
from mirascene.geometry.points import finite_rows
from mirascene.geometry.types import Correspondences

__all__ = [
    "depth_edge_score",
    "extract_correspondences",
    "extract_scene_correspondences",
]

_DEFAULT = CorrespondenceConfig()
"""The paper's thresholds (the config is frozen, so one shared default is safe)."""


def depth_edge_score(
    depth: np.ndarray,
    valid: np.ndarray | None = None,
    radius: int = 3,
    dilation: int = 1,
    eps: float = 1e-6,
) -> np.ndarray:
    """Dilated relative depth range, the per-pixel depth-edge score of a whole scene.

    ``rho_u = (d_max - d_min) / (|d_mean| + eps)`` over the valid pixels of the
    ``(2 radius + 1)^2`` window centred on ``u`` (invalid pixels are ignored; at the image border
    the window is clipped to the image). The score is then dilated,

        score_u = max_{v valid, ||v - u||_inf <= dilation} rho_v,

    so that for every threshold ``tau``: ``score > tau`` equals the binary dilation by a
    ``(2 dilation + 1)^2`` square of the edge mask ``valid & (rho > tau)`` (threshold then
    dilate), or'ed with ``~valid``. Invalid pixels get ``+inf`` (they are never kept).

    Computed once per scene and shared by all objects (:func:`extract_scene_correspondences`).
    It runs in single precision (``rho`` is a ratio compared with thresholds ~0.05, so a
    relative precision of 1e-6 is ample) over row strips that stay in cache, with separable
    sliding min/max/sum by doubling: about 5 ms at 518 x 518 on one core.

    Args:
        depth: ``(H, W)`` depth map (``d = -Z`` of the PCM).
        valid: ``(H, W)`` bool; default ``isfinite(depth) & (depth > 0)``. Always and'ed with
            finiteness of the depth.
        radius: window radius ``r`` (paper: 3).
        dilation: square dilation radius (0: no dilation).
        eps: ``epsilon`` of the denominator.

    Returns:
        ``(H, W)`` float32 score.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise ValueError(f"depth must be (H, W), got shape {depth.shape}")
    if int(radius) != radius or int(dilation) != dilation or radius < 0 or dilation < 0:
        raise ValueError(f"radius and dilation must be integers >= 0, got {radius}, {dilation}")
    radius, dilation = int(radius), int(dilation)
    with np.errstate(over="ignore", invalid="ignore"):
        d = depth.astype(np.float32)
        ok = np.isfinite(d)
        if valid is None:
            ok &= d > 0
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != depth.shape:
            raise ValueError(f"valid shape {valid.shape} does not match depth {depth.shape}")
        ok &= valid
    h = d.shape[0]
    halo = radius + dilation
    out = np.empty(d.shape, dtype=np.float32)
    # Strips of _STRIP output rows plus a halo: every row kept has its whole (dilated) window
    # inside the strip or clipped by the true image border, so the result is the same as one
    # pass over the image; the strips only keep the working set in cache.
    for i0 in range(0, h, _STRIP):
        i1 = min(h, i0 + _STRIP)
        a0, a1 = max(0, i0 - halo), min(h, i1 + halo)
        rho = _relative_range(d[a0:a1], ok[a0:a1], radius, np.float32(eps))
        if dilation:
            rho = _window(rho, dilation, np.maximum, -np.inf)
        out[i0:i1] = rho[i0 - a0 : i1 - a0]
    out[~ok] = np.inf
    return out


_STRIP = 64
"""Output rows per strip of :func:`depth_edge_score`."""


def _relative_range(d: np.ndarray, ok: np.ndarray, r: int, eps: np.float32) -> np.ndarray:
    """``rho`` of every pixel of ``d`` (window clipped at the array border); -inf where not ok."""
    all_ok = bool(ok.all())
    hi = d if all_ok else np.where(ok, d, np.float32(-np.inf))
    lo = d if all_ok else np.where(ok, d, np.float32(np.inf))
    d_max = _window(hi, r, np.maximum, -np.inf)
    d_min = _window(lo, r, np.minimum, np.inf)
    total = _window(d if all_ok else np.where(ok, d, np.float32(0)), r, np.add, 0.0)
    if all_ok:  # clipped-window pixel count, separable
        count = np.multiply.outer(_clipped_counts(d.shape[0], r), _clipped_counts(d.shape[1], r))
    else:
        count = _window(ok.astype(np.float32), r, np.add, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = (d_max - d_min) / (np.abs(total / count) + eps)
    if not all_ok:
        rho[~ok] = -np.inf
    return rho


def _clipped_counts(n: int, r: int) -> np.ndarray:
    """Number of indices of ``[i - r, i + r]`` inside ``[0, n)``, for each ``i``."""
    i = np.arange(n)
    return (np.minimum(i + r, n - 1) - np.maximum(i - r, 0) + 1).astype(np.float32)


def _window(a: np.ndarray, r: int, op: np.ufunc, fill: float) -> np.ndarray:
    """``op``-reduction of ``a (h, w)`` over the ``(2r+1)^2`` window clipped to the array.

    ``fill`` is the identity of ``op`` (-inf for max, +inf for min, 0 for add), used to pad.
    """
    if r == 0:
        return a
    h, w = a.shape
    p = np.full((h + 2 * r, w), fill, dtype=a.dtype)
    p[r : r + h] = a
    x = _slide(p, 2 * r + 1, h, 0, op)
    q = np.full((h, w + 2 * r), fill, dtype=a.dtype)
    q[:, r : r + w] = x
    return _slide(q, 2 * r + 1, w, 1, op)


def _slide(p: np.ndarray, length: int, n: int, axis: int, op: np.ufunc) -> np.ndarray:
    """``out[k] = op.reduce(p[k : k + length])`` along ``axis`` for ``k < n``, by doubling.

    Windows of ``2^j`` are built by ``j`` pairwise ops; an idempotent ``op`` (max, min) then
    covers ``length`` with two overlapping power-of-two windows, ``add`` with its binary
    decomposition. ``p`` has ``n + length - 1`` entries along ``axis``.
    """

    def part(x: np.ndarray, start: int, size: int) -> np.ndarray:
        return x[start : start + size] if axis == 0 else x[:, start : start + size]

    tables = [p]
    m, k = p.shape[axis], 1
    while 2 * k <= length:
        tables.append(op(part(tables[-1], 0, m - k), part(tables[-1], k, m - k)))
        m, k = m - k, 2 * k
    if op is not np.add:
        return op(part(tables[-1], 0, n), part(tables[-1], length - k, n))
    out, offset = part(tables[-1], 0, n), k
    for j in range(len(tables) - 2, -1, -1):
        if length - offset >= 1 << j:
            out = out + part(tables[j], offset, n)
            offset += 1 << j
    return out


def extract_correspondences(
    ccm: np.ndarray,
    pcm: np.ndarray,
    mask: np.ndarray,
    ccm_valid: np.ndarray | None = None,
    pcm_valid: np.ndarray | None = None,
    edge_score: np.ndarray | None = None,
    config: CorrespondenceConfig = _DEFAULT,
) -> Correspondences:
    """Correspondences of one object: ``Omega`` then the depth-edge filter.

    ``Omega = mask & ccm_valid & pcm_valid & isfinite(C) & isfinite(P) & (||C|| > tau_origin)``;
    kept: ``Omega & (edge_score <= tau)`` with ``tau = tau_edge``, relaxed to
    ``tau_edge * f`` (``f`` in ``edge_relax_factors``) while more than ``max_edge_removal`` of
    ``Omega`` would be removed, and the filter disabled (``edge_threshold=None``) if every
    threshold removes too much.

    Args:
        ccm: ``(H, W, 3)`` full-image CCM (canonical coordinates, e.g. from ``paste_crop``).
        pcm: ``(H, W, 3)`` scene point map, OpenGL camera frame.
        mask: ``(H, W)`` bool object mask.
        ccm_valid: ``(H, W)`` bool; default ``isfinite(ccm)`` on all three channels.
        pcm_valid: ``(H, W)`` bool; default finite with depth ``-Z > 0``.
        edge_score: ``(H, W)`` :func:`depth_edge_score` of the scene; computed from the PCM
            depth (and ``pcm_valid``) with ``config``'s radius and dilation when None.
        config: thresholds.

    Returns:
        :class:`~mirascene.geometry.types.Correspondences`, pixels in row-major order.
    """
    ccm, pcm, mask = np.asarray(ccm), np.asarray(pcm), np.asarray(mask)
    if ccm.ndim != 3 or ccm.shape[2] != 3:
        raise ValueError(f"ccm must be (H, W, 3), got shape {ccm.shape}")
    hw = ccm.shape[:2]
    _check_shape("pcm", pcm.shape, (*hw, 3), ccm.shape)
    _check_shape("mask", mask.shape, hw, ccm.shape)
    if ccm_valid is not None:
        ccm_valid = np.asarray(ccm_valid, dtype=bool)
        _check_shape("ccm_valid", ccm_valid.shape, hw, ccm.shape)
    pcm_ok = _pcm_ok(pcm, pcm_valid, hw, ccm.shape)
    if edge_score is None:
        edge_score = depth_edge_score(
            -pcm[..., 2], pcm_ok, config.edge_radius, config.edge_dilation
        )
    else:
        edge_score = np.asarray(edge_score)
        _check_shape("edge_score", edge_score.shape, hw, ccm.shape)
    mask = mask.astype(bool, copy=False)
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return _extract_one(ccm, pcm, mask, ccm_valid, pcm_ok, edge_score, config, rows, cols)


def extract_scene_correspondences(
    ccms: np.ndarray,
    pcm: np.ndarray,
    masks: np.ndarray,
    ccm_valid: np.ndarray | None = None,
    pcm_valid: np.ndarray | None = None,
    config: CorrespondenceConfig = _DEFAULT,
) -> list[Correspondences]:
    """:func:`extract_correspondences` for every object of a scene, sharing the edge score.

    The PCM validity and :func:`depth_edge_score` are computed once; each object is then
    processed inside its mask's bounding box only, which is exact (every per-pixel quantity is
    local once the score is known). Result ``k`` equals
    ``extract_correspondences(ccms[k], pcm, masks[k], ccm_valid[k], pcm_valid, None, config)``.

    Args:
        ccms: ``(K, H, W, 3)`` full-image CCMs.
        pcm: ``(H, W, 3)`` scene point map.
        masks: ``(K, H, W)`` bool object masks.
        ccm_valid: ``(K, H, W)`` bool, default ``isfinite(ccms)``.
        pcm_valid: ``(H, W)`` bool, default finite with depth ``> 0``.
        config: thresholds.

    Returns:
        ``K`` :class:`~mirascene.geometry.types.Correspondences`, in object order.
    """
    ccms, pcm, masks = np.asarray(ccms), np.asarray(pcm), np.asarray(masks)
    if ccms.ndim != 4 or ccms.shape[3] != 3:
        raise ValueError(f"ccms must be (K, H, W, 3), got shape {ccms.shape}")
    k, h, w = ccms.shape[:3]
    _check_shape("pcm", pcm.shape, (h, w, 3), ccms.shape)
    _check_shape("masks", masks.shape, (k, h, w), ccms.shape)
    if ccm_valid is not None:
        ccm_valid = np.asarray(ccm_valid, dtype=bool)
        _check_shape("ccm_valid", ccm_valid.shape, (k, h, w), ccms.shape)
    pcm_ok = _pcm_ok(pcm, pcm_valid, (h, w), ccms.shape)
    score = depth_edge_score(-pcm[..., 2], pcm_ok, config.edge_radius, config.edge_dilation)
    masks = masks.astype(bool, copy=False)
    any_row, any_col = masks.any(axis=2), masks.any(axis=1)  # (K, H), (K, W): the bboxes
    return [
        _extract_one(
            ccms[i],
            pcm,
            masks[i],
            None if ccm_valid is None else ccm_valid[i],
            pcm_ok,
            score,
            config,
            np.flatnonzero(any_row[i]),
            np.flatnonzero(any_col[i]),
        )
        for i in range(k)
    ]


def _extract_one(
    ccm: np.ndarray,
    pcm: np.ndarray,
    mask: np.ndarray,
    ccm_valid: np.ndarray | None,
    pcm_ok: np.ndarray,
    score: np.ndarray,
    config: CorrespondenceConfig,
    rows: np.ndarray,
    cols: np.ndarray,
) -> Correspondences:
    """Core of one object on shape-checked inputs, restricted to the mask's bounding box.

    ``rows``/``cols`` are the indices of the mask's non-empty rows and columns.
    """
    if rows.size == 0:
        return _empty(ccm, pcm, config.tau_edge)
    win = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    c, p = ccm[win], pcm[win]
    omega = mask[win] & pcm_ok[win] & finite_rows(c)
    if ccm_valid is not None:
        omega &= ccm_valid[win]
    with np.errstate(invalid="ignore", over="ignore"):
        c64 = c.astype(np.float64, copy=False)
        norm = np.sqrt(c64[..., 0] ** 2 + c64[..., 1] ** 2 + c64[..., 2] ** 2)
        omega &= norm > config.tau_origin
    n = int(omega.sum())
    if n == 0:
        return _empty(ccm, pcm, config.tau_edge)
    s = score[win]
    keep, threshold = omega, None
    for tau in (config.tau_edge, *(config.tau_edge * f for f in config.edge_relax_factors)):
        cand = omega & (s <= tau)
        if n - int(cand.sum()) <= config.max_edge_removal * n:
            keep, threshold = cand, float(tau)
            break
    ii, jj = np.nonzero(keep)
    return Correspondences(
        pixels=np.stack([ii + rows[0], jj + cols[0]], axis=1).astype(np.int64),
        canonical=c[ii, jj],
        camera=p[ii, jj],
        candidates=n,
        edge_threshold=threshold,
    )


def _pcm_ok(pcm: np.ndarray, pcm_valid: np.ndarray | None, hw: tuple, ref: tuple) -> np.ndarray:
    """``pcm_valid`` (default: depth ``-Z > 0``) and'ed with finiteness of all three channels."""
    finite = finite_rows(pcm)
    if pcm_valid is None:
        with np.errstate(invalid="ignore"):
            return finite & (pcm[..., 2] < 0)
    pcm_valid = np.asarray(pcm_valid, dtype=bool)
    _check_shape("pcm_valid", pcm_valid.shape, hw, ref)
    return finite & pcm_valid


def _empty(ccm: np.ndarray, pcm: np.ndarray, tau: float) -> Correspondences:
    return Correspondences(
        pixels=np.zeros((0, 2), dtype=np.int64),
        canonical=np.zeros((0, 3), dtype=ccm.dtype),
        camera=np.zeros((0, 3), dtype=pcm.dtype),
        candidates=0,
        edge_threshold=float(tau),
    )


def _check_shape(name: str, shape: tuple, expected: tuple, ref: tuple) -> None:
    if tuple(shape) != tuple(expected):
        raise ValueError(
            f"{name} has shape {tuple(shape)}, expected {tuple(expected)} "
            f"(from the CCM shape {tuple(ref)})"
        )
