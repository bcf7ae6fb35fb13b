"""Occupancy grids of the canonical cube ``[-0.5, 0.5]^3`` (the geometry target of the paper).

Index convention, for a grid of resolution ``N`` (voxel side ``h = 1 / N``): ``occ[i, j, k]`` is
the voxel ``[i h - 0.5, (i + 1) h - 0.5] x [j h - 0.5, ...] x [k h - 0.5, ...]`` along
``(x, y, z)``, centred at ``((i + 0.5) / N - 0.5, (j + 0.5) / N - 0.5, (k + 0.5) / N - 0.5)``.
A point ``p`` lies in voxel ``floor((p + 0.5) N)`` (clipped to ``N - 1`` on the upper faces).

Surface occupancy marks the voxels the surface passes through (the official release's binary
structure is such a surface grid, voxels intersected by the triangles). Here the surface is
sampled on a deterministic lattice per triangle (steps of at most ``h / 4`` along its two
shorter edges), and every voxel holding a sample is marked, so a voxel the surface crosses by
less than about ``h / 4`` may be missed. ``fill=True`` also marks the enclosed interior.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy import ndimage

SAMPLES_PER_VOXEL = 4
"""Default lattice density: steps of at most ``h / 4`` along the edges, so every surface point
is within ``h / 4`` of a sample. On the procedural assets this marks as many voxels as the
earlier equilateral lattice at ``h / 3`` (within 2.5%) at half the time; voxels the surface only
grazes near a corner or an edge can still be missed."""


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


def _sample_chunks(triangles: np.ndarray, spacing: float, max_points: int = 1 << 21):
    """Yield ``(S_c, 3)`` chunks of :func:`surface_samples`, at most ~``max_points`` each."""
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    if len(tri) == 0:
        return
    # Put the longest edge opposite vertex 0, so the lattice runs along the two shorter edges.
    lengths = np.linalg.norm(tri[:, [2, 0, 1]] - tri[:, [1, 2, 0]], axis=2)  # edge opposite v_i
    order = np.argsort(-lengths, axis=1, kind="stable")
    tri = np.take_along_axis(tri, order[:, :, None], axis=1)
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    n1 = np.maximum(np.ceil(np.linalg.norm(e1, axis=1) / spacing), 1).astype(np.int64)
    n2 = np.maximum(np.ceil(np.linalg.norm(e2, axis=1) / spacing), 1).astype(np.int64)
    n3 = np.maximum(np.ceil(np.linalg.norm(e2 - e1, axis=1) / spacing), 1).astype(np.int64)
    cost = (n1 + 1) * (n2 + 1) + n3 + 1
    bounds = np.searchsorted(np.cumsum(cost), np.arange(max_points, cost.sum(), max_points))
    for sel in np.split(np.arange(len(tri)), bounds):
        if len(sel):
            yield _triangle_lattice(tri[sel], e1[sel], e2[sel], n1[sel], n2[sel], n3[sel])


def _triangle_lattice(tri, e1, e2, n1, n2, n3) -> np.ndarray:
    """Samples ``v0 + (a / n1) e1 + (b / n2) e2`` with ``a / n1 + b / n2 <= 1`` (a lattice of
    parallelogram cells of sides at most ``spacing``, so every point of a triangle lies within
    ``spacing`` of a sample), plus ``n3 + 1`` samples along the edge ``v1 v2``."""
    rows = n2 + 1
    counts = (n1 + 1) * rows
    t = np.repeat(np.arange(len(tri)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    a, b = local // rows[t], local % rows[t]
    keep = a * n2[t] + b * n1[t] <= n1[t] * n2[t]
    t, a, b = t[keep], a[keep], b[keep]
    inner = tri[t, 0] + (a / n1[t])[:, None] * e1[t] + (b / n2[t])[:, None] * e2[t]
    te = np.repeat(np.arange(len(tri)), n3 + 1)
    c = np.arange(len(te)) - np.repeat(np.cumsum(n3 + 1) - (n3 + 1), n3 + 1)
    edge = tri[te, 1] + (c / n3[te])[:, None] * (tri[te, 2] - tri[te, 1])
    return np.concatenate([inner, edge])


def surface_samples(triangles: np.ndarray, spacing: float) -> np.ndarray:
    """``(S, 3)`` deterministic samples of ``(T, 3, 3)`` triangles, every surface point within
    ``spacing`` of a sample: per triangle a lattice along its two shorter edges with
    ``ceil(edge / spacing)`` steps each, plus samples along its longest edge (vertices and
    edges included)."""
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


def yaw_symmetry_fits(occupancy: np.ndarray, angles: int = 72, tolerance: int = 1) -> np.ndarray:
    """``(angles,)`` how well the shape maps onto itself under each turn about the canonical up
    axis ``+Z``: the share of the occupied voxel centres ``p`` whose turned position
    ``R_z(theta_k) p``, ``theta_k = 2 pi k / angles``, falls in the occupancy dilated by
    ``tolerance`` voxels (3D cross, ``scipy.ndimage.binary_dilation``); outside the grid counts
    as empty.

    ``k = 0`` scores 1; a shape of revolution about the axis scores ~1 at every ``k``; a box
    with a square footprint at the quarter turns. An empty grid scores 1 everywhere (nothing to
    tell the turns apart).
    """
    occ = np.asarray(occupancy, dtype=bool)
    cells = np.argwhere(occ)
    if not len(cells):
        return np.ones(angles)
    n = occ.shape[0]
    p = (cells + 0.5) / n - 0.5  # occupancy_to_points
    grown = ndimage.binary_dilation(occ, iterations=tolerance) if tolerance > 0 else occ
    theta = np.arange(angles) * (2 * np.pi / angles)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    turned = np.stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1]], -1)  # (A, M, 2)
    ij = np.floor((turned + 0.5) * n).astype(np.int64)
    k = np.broadcast_to(cells[:, 2], ij.shape[:2])  # a turn about Z keeps each voxel's layer
    inside = ((ij >= 0) & (ij < n)).all(-1)
    hit = np.zeros(ij.shape[:2], dtype=bool)
    hit[inside] = grown[ij[..., 0][inside], ij[..., 1][inside], k[inside]]
    return hit.mean(1)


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
    "yaw_symmetry_fits",
]
