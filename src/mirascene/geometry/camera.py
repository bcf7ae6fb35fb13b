"""Pinhole camera maths in the conventions of docs/conventions.md (OpenGL frame, pixel centres at
+0.5).

Camera frame: +X right, +Y up, -Z forward; a point at depth ``d > 0`` has ``Z = -d``. Pixels:
``(u, v)`` with ``u`` to the right and ``v`` down, pixel ``(i, j)`` (row, column) covers
``[j, j+1] x [i, i+1]`` and has its centre at ``(u, v) = (j + 0.5, i + 0.5)``.

Intrinsics are the usual zero-skew matrix ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` acting on
the *image-convention* direction ``(X/d, -Y/d, 1)``; from a horizontal field of view
``fx = fy = (W/2) / tan(fov_x/2)``, ``cx = W/2``, ``cy = H/2``.

Reference: paper, Appendix "Robust Geometric Alignment", paragraph "Camera-space point map"
(``X = (u-cx) d / fx``, ``Y = -(v-cy) d / fy``, ``Z = -d``); Hartley & Zisserman, *Multiple View
Geometry*, Sec. 6.1 for the pinhole model.

Every function is batched: leading dimensions ``...`` broadcast between arguments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "PixelIndex",
    "Projection",
    "depth_from_pcm",
    "depth_valid_mask",
    "fov_from_intrinsics",
    "intrinsics_from_fov",
    "pixel_of_uv",
    "project_points",
    "unproject_depth",
]


@dataclass(frozen=True)
class Projection:
    """Result of :func:`project_points`."""

    uv: np.ndarray
    """``(..., N, 2)`` float pixel coordinates ``(u, v)``, u right, v down; pixel ``(i, j)``'s
    centre is ``(j + 0.5, i + 0.5)``. Not meaningful where ``in_front`` is False."""
    depth: np.ndarray
    """``(..., N)`` depth ``d = -Z``."""
    in_front: np.ndarray
    """``(..., N)`` bool, ``d > 0`` (finite): the point is in front of the camera."""


@dataclass(frozen=True)
class PixelIndex:
    """Result of :func:`pixel_of_uv`: the integer pixel containing each ``(u, v)``."""

    row: np.ndarray
    """``(...,)`` int64 ``floor(v)``; ``-1`` where ``uv`` is not finite, and clamped to
    ``[-1, max(H, W)]`` (so still outside) for points far off the image."""
    col: np.ndarray
    """``(...,)`` int64 ``floor(u)``, same clamping as ``row``."""
    inside: np.ndarray
    """``(...,)`` bool, ``0 <= row < height`` and ``0 <= col < width``."""


def intrinsics_from_fov(fov_x: float | np.ndarray, width: int, height: int) -> np.ndarray:
    """Intrinsics from a horizontal field of view.

    ``fx = fy = (W/2) / tan(fov_x/2)``, ``cx = W/2``, ``cy = H/2``.

    Args:
        fov_x: ``(...)`` horizontal field of view in radians, in ``(0, pi)``.
        width, height: image size ``W, H`` in pixels.

    Returns:
        ``(..., 3, 3)`` float64 matrices ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``.
    """
    fov = np.asarray(fov_x, dtype=np.float64)
    if np.any(~np.isfinite(fov)) or np.any(fov <= 0) or np.any(fov >= np.pi):
        raise ValueError(f"fov_x must be in (0, pi) radians, got {fov_x!r}")
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got width={width}, height={height}")
    f = (width / 2.0) / np.tan(fov / 2.0)
    k = np.zeros((*fov.shape, 3, 3))
    k[..., 0, 0] = f
    k[..., 1, 1] = f
    k[..., 0, 2] = width / 2.0
    k[..., 1, 2] = height / 2.0
    k[..., 2, 2] = 1.0
    return k


def fov_from_intrinsics(K: np.ndarray, width: int) -> np.ndarray:
    """Horizontal field of view of ``K``: ``fov_x = 2 atan(W / (2 fx))``.

    Args:
        K: ``(..., 3, 3)`` intrinsics.
        width: image width ``W`` in pixels.

    Returns:
        ``(...)`` float64 field of view in radians (a 0-d array for a single ``K``).
    """
    K = np.asarray(K, dtype=np.float64)
    _check_k(K)
    return 2.0 * np.arctan(width / (2.0 * K[..., 0, 0]))


def depth_valid_mask(depth: np.ndarray) -> np.ndarray:
    """``(...)`` bool: depth is finite and ``> 0``."""
    depth = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0)


def unproject_depth(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-space point map (PCM) of a depth map, OpenGL camera frame.

    For pixel ``(i, j)`` with centre ``u = j + 0.5``, ``v = i + 0.5`` and depth ``d``:
    ``X = (u - cx) d / fx``, ``Y = -(v - cy) d / fy``, ``Z = -d``.

    Args:
        depth: ``(..., H, W)`` depth ``d`` (distance along the optical axis, > 0).
        K: ``(..., 3, 3)`` intrinsics, broadcast against the leading dims of ``depth``.

    Returns:
        ``(..., H, W, 3)`` float64 points; NaN where the depth is invalid (non-finite or
        ``<= 0``, see :func:`depth_valid_mask`).
    """
    depth = np.asarray(depth, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if depth.ndim < 2:
        raise ValueError(f"depth must be (..., H, W), got shape {depth.shape}")
    _check_k(K)
    h, w = depth.shape[-2:]
    fx, fy, cx, cy = (K[..., a, b][..., None, None] for a, b in ((0, 0), (1, 1), (0, 2), (1, 2)))
    u = np.arange(w, dtype=np.float64) + 0.5
    v = (np.arange(h, dtype=np.float64) + 0.5)[:, None]
    d = np.where(depth_valid_mask(depth), depth, np.nan)
    x = (u - cx) * d / fx
    y = -(v - cy) * d / fy
    z = np.broadcast_to(-d, x.shape)
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def project_points(points: np.ndarray, K: np.ndarray) -> Projection:
    """Project camera-frame points to pixels, the inverse of :func:`unproject_depth`.

    With ``d = -Z``: ``u = cx + fx X / d``, ``v = cy - fy Y / d``. A point unprojected from
    pixel ``(i, j)`` projects back to its centre ``(j + 0.5, i + 0.5)``.

    Args:
        points: ``(..., N, 3)`` OpenGL camera-frame points.
        K: ``(..., 3, 3)`` intrinsics, broadcast against the leading dims of ``points``.

    Returns:
        :class:`Projection` with ``uv (..., N, 2)``, ``depth (..., N)``, ``in_front (..., N)``.
        ``uv`` is computed for every point (inf/NaN at ``d = 0``); use ``in_front``.
    """
    points = np.asarray(points, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if points.ndim < 2 or points.shape[-1] != 3:
        raise ValueError(f"points must be (..., N, 3), got shape {points.shape}")
    _check_k(K)
    fx, fy, cx, cy = (K[..., a, b][..., None] for a, b in ((0, 0), (1, 1), (0, 2), (1, 2)))
    d = -points[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = cx + fx * points[..., 0] / d
        v = cy - fy * points[..., 1] / d
        in_front = np.isfinite(d) & (d > 0)
    u, v = np.broadcast_arrays(u, v)
    return Projection(uv=np.stack([u, v], axis=-1), depth=d, in_front=in_front)


def pixel_of_uv(uv: np.ndarray, height: int, width: int) -> PixelIndex:
    """Integer pixel containing each point: ``row = floor(v)``, ``col = floor(u)``.

    Pixel ``(i, j)`` covers ``[j, j+1) x [i, i+1)`` in ``(u, v)``, so its centre
    ``(j + 0.5, i + 0.5)`` maps to ``(i, j)``.

    Args:
        uv: ``(..., 2)`` pixel coordinates ``(u, v)``.
        height, width: image size.

    Returns:
        :class:`PixelIndex` with ``row``, ``col`` (int64, ``-1`` where not finite) and
        ``inside`` (bool), each of shape ``(...)``.
    """
    uv = np.asarray(uv, dtype=np.float64)
    if uv.shape[-1:] != (2,):
        raise ValueError(f"uv must be (..., 2), got shape {uv.shape}")
    finite = np.isfinite(uv).all(axis=-1)
    fl = np.floor(np.where(np.isfinite(uv), uv, -1.0))
    # clamp before the integer cast so huge finite values do not overflow int64
    fl = np.clip(fl, -1.0, float(max(height, width)))
    col = fl[..., 0].astype(np.int64)
    row = fl[..., 1].astype(np.int64)
    col[~finite] = -1
    row[~finite] = -1
    inside = finite & (row >= 0) & (row < height) & (col >= 0) & (col < width)
    return PixelIndex(row=row, col=col, inside=inside)


def depth_from_pcm(pcm: np.ndarray) -> np.ndarray:
    """Depth of a point map: ``d = -Z``. ``(..., 3) -> (...)``."""
    pcm = np.asarray(pcm)
    if pcm.shape[-1:] != (3,):
        raise ValueError(f"pcm must be (..., 3), got shape {pcm.shape}")
    return -pcm[..., 2]


def _check_k(K: np.ndarray) -> None:
    if K.shape[-2:] != (3, 3):
        raise ValueError(f"K must be (..., 3, 3), got shape {K.shape}")
