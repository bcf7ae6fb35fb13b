"""Occupancy grids of the canonical cube ``[-0.5, 0.5]^3`` (the geometry target of the paper).

Index convention, for a grid of resolution ``N`` (voxel side ``h = 1 / N``): ``occ[i, j, k]`` is
the voxel ``[i h - 0.5, (i + 1) h - 0.5] x [j h - 0.5, ...] x [k h - 0.5, ...]`` along
``(x, y, z)``, centred at ``((i + 0.5) / N - 0.5, (j + 0.5) / N - 0.5, (k + 0.5) / N - 0.5)``.
A point ``p`` lies in voxel ``floor((p + 0.5) N)`` (clipped to ``N - 1`` on the upper faces).

Surface occupancy marks the voxels the surface passes through (the official release's binary
structure is such a surface grid, voxels intersected by the triangles). Here the surface is
sampled on a deterministic barycentric lattice per triangle with spacing at most ``h / 3``, and
every voxel holding a sample is marked, so a voxel the surface crosses by less than about
``h / 3`` may be missed. ``fill=True`` also marks the enclosed interior.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy import ndimage

SAMPLES_PER_VOXEL = 3
"""Default lattice density: samples at most ``h / 3`` apart. On a sphere this finds about 90% of
the voxels an exact triangle-box test would (the rest are crossed only near a corner or edge);
6 per voxel finds about 96% at four times the cost."""


def voxel_centers(resolution: int) -> np.ndarray:
    """``(N, N, N, 3)`` centres: ``[i, j, k] -> ((i + 0.5) / N - 0.5, (j + .5) / N - .5, ...)``."""
    n = _check_resolution(resolution)
    c = (np.arange(n, dtype=np.float64) + 0.5) / n - 0.5
    return np.stack(np.meshgrid(c, c, c, indexing="ij"), axis=-1)


def occupancy_to_points(occupancy: np.ndarray) -> np.ndarray:
    """``(M, 3)`` centres of the occupied voxels of an ``(N, N, N)`` grid, (C order)."""
    occ = np.asarray(occupancy, dtype=bool)
    if occ.ndim != 3 or len(set(occ.shape)) != 1:
        raise ValueError(f"expected an (N, N, N) grid, got shape {occ.shape}")
    return (np.argwhere(occ) + 0.5) / occ.shape[0] - 0.5


def points_to_voxels(points: np.ndarray, resolution: int) -> np.ndarray:
    """``(M, 3)`` int indices of the voxels holding the ``(P, 3)`` points; points outside the
    closed cube ``[-0.5, 0.5]^3`` (or not finite) are dropped."""
    n = _check_resolution(resolution)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    inside = np.isfinite(p).all(1) & (np.abs(p) <= 0.5).all(1)
    return np.minimum(np.floor((p[inside] + 0.5) * n).astype(np.int64), n - 1)


def _lattice(n: int) -> np.ndarray:
    """``((n + 1)(n + 2) / 2, 3)`` barycentric weights ``(a, b, c) / n`` with ``a + b + c = n``."""
    a, b = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    keep = a + b <= n
    a, b = a[keep], b[keep]
    return np.stack([n - a - b, a, b], axis=1).astype(np.float64) / n


def _sample_chunks(triangles: np.ndarray, spacing: float, max_points: int = 1 << 21):
    """Yield ``(S_c, 3)`` chunks of :func:`surface_samples`, at most ~``max_points`` each."""
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    if len(tri) == 0:
        return
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(1)
    steps = np.maximum(np.ceil(edges / spacing), 1).astype(np.int64)
    for n in np.unique(steps):
        weights = _lattice(int(n))
        group = tri[steps == n]
        per = max(1, max_points // len(weights))
        for start in range(0, len(group), per):
            yield np.einsum("sv,tvd->tsd", weights, group[start : start + per]).reshape(-1, 3)


def surface_samples(triangles: np.ndarray, spacing: float) -> np.ndarray:
    """``(S, 3)`` deterministic samples of ``(T, 3, 3)`` triangles, neighbours at most
    ``spacing`` apart: each triangle gets a barycentric lattice of ``n = ceil(longest edge /
    spacing)`` steps per edge (its vertices and edges included)."""
    chunks = list(_sample_chunks(triangles, spacing))
    return np.concatenate(chunks) if chunks else np.zeros((0, 3))


def voxelize(
    mesh: trimesh.Trimesh,
    resolution: int,
    fill: bool = False,
    samples_per_voxel: int = SAMPLES_PER_VOXEL,
) -> np.ndarray:
    """``(N, N, N)`` bool occupancy of the canonical cube by a canonical mesh.

    Args:
        mesh: triangles in canonical coordinates; parts outside ``[-0.5, 0.5]^3`` are ignored.
        resolution: ``N``.
        fill: also mark voxels enclosed by the surface voxels (holes of the surface grid,
            6-connected background, ``scipy.ndimage.binary_fill_holes``). An open surface (a
            mug, a bowl) encloses nothing, so its cavity stays empty.
        samples_per_voxel: surface samples per voxel side (lattice spacing ``h / value``).

    Returns:
        ``occ[i, j, k]`` for the voxel centred at ``((i + .5) / N - .5, (j + .5) / N - .5,
        (k + .5) / N - .5)``. Deterministic: the same mesh gives the same grid.
    """
    n = _check_resolution(resolution)
    occ = np.zeros((n, n, n), dtype=bool)
    tri = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces, dtype=np.int64)]
    if samples_per_voxel < 1:
        raise ValueError(f"samples_per_voxel must be >= 1, got {samples_per_voxel}")
    for chunk in _sample_chunks(tri, 1.0 / (n * samples_per_voxel)):
        idx = points_to_voxels(chunk, n)
        occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    if fill:
        occ = ndimage.binary_fill_holes(occ)
    return occ


def _check_resolution(resolution: int) -> int:
    n = int(resolution)
    if n < 1 or n != resolution:
        raise ValueError(f"resolution must be a positive integer, got {resolution}")
    return n


__all__ = [
    "SAMPLES_PER_VOXEL",
    "occupancy_to_points",
    "points_to_voxels",
    "surface_samples",
    "voxel_centers",
    "voxelize",
]
