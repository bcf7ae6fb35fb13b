"""Colour maps shared by contact sheets, reconstruction outputs and reports.

Depth as colour uses a piecewise-linear approximation of matplotlib's *viridis* (nine
anchors, sampled at ``t = 0, 1/8, ..., 1``): perceptually ordered and monotone in luma, so
depth order survives greyscale printing; no matplotlib needed. CCMs are shown as RGB
``clip(xyz + 0.5, 0, 1)``; instances in the Tableau 10 palette over a dimmed image.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

VIRIDIS_ANCHORS = np.array(
    [
        [68, 1, 84],
        [71, 44, 122],
        [59, 82, 139],
        [44, 113, 142],
        [33, 145, 140],
        [39, 173, 129],
        [92, 200, 99],
        [170, 220, 50],
        [253, 231, 37],
    ],
    dtype=np.float64,
)
"""``(9, 3)`` sRGB 0-255 values of viridis at ``t = i / 8``; their luma rises monotonically."""

INSTANCE_COLOURS = np.array(
    [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [188, 189, 34],
        [23, 190, 207],
        [127, 127, 127],
    ],
    dtype=np.float64,
)
"""Instance ``k`` is drawn in colour ``k % 10`` (the Tableau 10 palette)."""


def viridis(t: np.ndarray) -> np.ndarray:
    """``(...)`` values in [0, 1] (clipped; NaN as 0) to ``(..., 3)`` uint8 viridis colours."""
    t = np.nan_to_num(np.clip(np.asarray(t, dtype=np.float64), 0.0, 1.0))
    x = t * (len(VIRIDIS_ANCHORS) - 1)
    i = np.minimum(np.floor(x).astype(np.int64), len(VIRIDIS_ANCHORS) - 2)
    f = (x - i)[..., None]
    rgb = VIRIDIS_ANCHORS[i] * (1.0 - f) + VIRIDIS_ANCHORS[i + 1] * f
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def depth_to_rgb(
    depth: np.ndarray,
    valid: np.ndarray | None = None,
    near: float | None = None,
    far: float | None = None,
    background: Sequence[int] = (0, 0, 0),
) -> np.ndarray:
    """Colour a depth map with :func:`viridis`, near bright (``t = 1``), far dark (``t = 0``).

    Args:
        depth: ``(H, W)`` depth ``d > 0``.
        valid: ``(H, W)`` bool; default finite and ``> 0``. Invalid pixels get ``background``.
        near, far: the depths mapped to ``t = 1`` and ``t = 0``; default the 2nd and 98th
            percentiles of the valid depths.

    Returns:
        ``(H, W, 3)`` uint8.
    """
    depth = np.asarray(depth, dtype=np.float64)
    valid = valid_depth(depth, valid)
    lo, hi = depth_range(depth, valid)
    near = lo if near is None else float(near)
    far = hi if far is None else float(far)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (far - depth) / max(far - near, 1e-12)
    out = viridis(np.where(valid, t, 0.0))
    out[~valid] = np.asarray(background, dtype=np.uint8)
    return out


def ccm_to_rgb(
    ccm: np.ndarray, valid: np.ndarray | None = None, background: Sequence[int] = (0, 0, 0)
) -> np.ndarray:
    """CCM ``(..., 3)`` in ``[-0.5, 0.5]^3`` to uint8 RGB ``round(255 clip(xyz + 0.5, 0, 1))``.

    ``-0.5 -> 0``, ``+0.5 -> 255``; pixels outside ``valid`` (default: finite) or not finite
    get ``background``.
    """
    ccm = np.asarray(ccm, dtype=np.float64)
    if ccm.shape[-1:] != (3,):
        raise ValueError(f"ccm must be (..., 3), got shape {ccm.shape}")
    ok = np.isfinite(ccm).all(axis=-1)
    if valid is not None:
        ok &= np.asarray(valid, dtype=bool)
    rgb = np.rint(np.clip(np.nan_to_num(ccm) + 0.5, 0.0, 1.0) * 255.0).astype(np.uint8)
    rgb[~ok] = np.asarray(background, dtype=np.uint8)
    return rgb


def masks_to_rgb(image: np.ndarray, masks: np.ndarray, alpha: float = 0.65) -> np.ndarray:
    """Visible masks ``(K, H, W)`` in instance colours, blended over a dimmed ``image``."""
    out = dimmed(image)
    for k, mask in enumerate(np.asarray(masks, dtype=bool)):
        colour = INSTANCE_COLOURS[k % len(INSTANCE_COLOURS)]
        out[mask] = (1.0 - alpha) * out[mask] + alpha * colour
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def ccm_overlay(image: np.ndarray, ccm: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Per-object CCMs ``(K, H, W, 3)`` as RGB over a dimmed ``(H, W, 3)`` image, object ``k``
    painted where ``valid[k]`` (default: finite) and later objects on top."""
    ccm = np.asarray(ccm)
    if ccm.ndim != 4 or ccm.shape[1:3] != np.shape(image)[:2] or ccm.shape[3] != 3:
        raise ValueError(f"ccm must be (K, {np.shape(image)[0]}, {np.shape(image)[1]}, 3)")
    out = np.clip(np.rint(dimmed(image)), 0, 255).astype(np.uint8)
    for k in range(ccm.shape[0]):
        ok = np.isfinite(ccm[k]).all(axis=-1)
        if valid is not None:
            ok &= np.asarray(valid[k], dtype=bool)
        out[ok] = ccm_to_rgb(ccm[k][ok])
    return out


def valid_depth(depth: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(depth) & (depth > 0)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != depth.shape:
            raise ValueError(f"valid {valid.shape} and depth {depth.shape} differ in shape")
        ok &= valid
    return ok


def depth_range(depth: np.ndarray, valid: np.ndarray) -> tuple[float, float]:
    if not valid.any():
        return 0.0, 1.0
    lo, hi = np.percentile(depth[valid], [2.0, 98.0])
    return float(lo), float(max(hi, lo + 1e-6))


def dimmed(image: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` float64 grey copy at 45 % brightness, the backdrop of overlays."""
    image = np.asarray(image, dtype=np.float64)
    luma = image @ np.array([0.2126, 0.7152, 0.0722])
    return np.repeat(0.45 * luma[..., None], 3, axis=-1)
