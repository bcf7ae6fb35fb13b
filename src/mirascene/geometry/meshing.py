"""Stage ``mesh``: canonical occupancy grids to triangle meshes, coloured from the input view.

``occupancy_to_mesh`` runs marching cubes (Lorensen and Cline, SIGGRAPH 1987; scikit-image's
implementation of Lewiner et al. 2003) on the Gaussian-smoothed occupancy, so the staircase of a
binary grid becomes a smooth surface through the centres of the surface voxels. Parts thinner
than three voxels (a table top, a lamp's pole and base at 32^3) keep their binary value, since
smoothing alone would erase them. ``project_vertex_colors`` gives each vertex the colour of the
pixel it projects to when the vertex is visible there (its depth matches the view's depth map),
and a fallback colour otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.ndimage import gaussian_filter

from mirascene.geometry.camera import project_points
from mirascene.geometry.types import PinholeCamera, Sim3


def occupancy_to_mesh(
    occupancy: np.ndarray, sigma: float = 0.8, level: float = 0.7, fill: bool = True
) -> trimesh.Trimesh:
    """A canonical mesh of the occupied region of ``occupancy (N, N, N)``.

    Voxel ``[i, j, k]`` is centred at ``((i + 0.5) / N - 0.5, ...)`` (the convention of
    :mod:`mirascene.geometry.voxels`). The grid is padded with empty voxels, optionally filled
    (surface voxels enclose a volume; ``scipy.ndimage.binary_fill_holes``), smoothed by a
    Gaussian of ``sigma`` voxels and cut at ``level``.

    Thick parts: surface voxels straddle the true surface, so it runs through their centres;
    for ``sigma = 0.8`` the smoothed field there is about ``Phi(0.5 / 0.8) = 0.73``, hence the
    default ``level = 0.7`` (0.5 would inflate the object by half a voxel on every side).

    Thin parts: the smoothed field of a one-voxel sheet peaks at ``2 Phi(0.625) - 1 = 0.47``
    and of a one-voxel line at ``0.47^2 = 0.22``, below any level that keeps thick parts
    calibrated, so they would vanish. The voxels outside the morphological opening of the grid
    by a ``3 x 3 x 3`` cube (those of parts less than three voxels thick, and lone voxels) keep
    their binary value 1 instead: the surface then passes ``(1 - level) / (1 - f_out)`` voxels
    outside their centres (``f_out`` the smoothed value of the empty neighbour), so a one-voxel
    sheet becomes a slab about 0.8 voxels thick and a one-voxel line a tube about 0.7 voxels
    wide. Thick parts, their edges and corners included, are untouched by the opening, so they
    mesh as with smoothing alone. Faces point outwards; an empty grid gives an empty mesh.
    """
    from scipy.ndimage import binary_fill_holes, binary_opening
    from skimage.measure import marching_cubes

    occ = np.asarray(occupancy, dtype=bool)
    if occ.ndim != 3 or len(set(occ.shape)) != 1:
        raise ValueError(f"occupancy must be a cubic (N, N, N) grid, got shape {occ.shape}")
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    n = occ.shape[0]
    if not occ.any():
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    if fill:
        occ = binary_fill_holes(occ)
    occ = np.pad(occ, 2)
    field = occ.astype(np.float32)
    if sigma > 0:
        field = gaussian_filter(field, sigma)
    thin = occ & ~binary_opening(occ, structure=np.ones((3, 3, 3), dtype=bool))
    field[thin] = 1.0
    verts, faces, _, _ = marching_cubes(field, level=level)
    verts = (verts - 2 + 0.5) / n - 0.5  # padded index -> voxel centre coordinates
    mesh = trimesh.Trimesh(verts, faces[:, ::-1], process=True)  # skimage winds inwards
    if mesh.volume < 0:
        mesh.invert()
    return mesh


@dataclass(frozen=True)
class VertexColors:
    """Colours projected onto a mesh."""

    colors: np.ndarray
    """``(V, 4)`` uint8 RGBA."""
    visible: np.ndarray
    """``(V,)`` bool: the vertex was seen in the view and took its pixel's colour."""


def project_vertex_colors(
    mesh: trimesh.Trimesh,
    pose: Sim3,
    camera: PinholeCamera,
    image: np.ndarray,
    depth: np.ndarray,
    mask: np.ndarray | None = None,
    tolerance: float = 0.02,
    fallback: np.ndarray | None = None,
) -> VertexColors:
    """Colour the vertices of a canonical ``mesh`` posed by ``pose`` from ``image (H, W, 3)``.

    A vertex at camera point ``p = s R v + t`` projecting to pixel ``(i, j)`` is visible when
    the pixel is inside the image (and ``mask``), the depth there is valid and
    ``|d(i, j) - (-p_z)| <= tolerance * d(i, j)``; it takes that pixel's colour. Others take
    ``fallback`` (default: the mean colour of the visible vertices, or grey).
    """
    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = np.clip(np.rint(np.asarray(img, float) * 255), 0, 255).astype(np.uint8)
    h, w = img.shape[:2]
    proj = project_points(pose.apply(np.asarray(mesh.vertices)), camera.intrinsics)
    col = np.floor(proj.uv[:, 0]).astype(np.int64)
    row = np.floor(proj.uv[:, 1]).astype(np.int64)
    inside = proj.in_front & (row >= 0) & (row < h) & (col >= 0) & (col < w)
    r, c = np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)
    d = np.asarray(depth)[r, c]
    ok = inside & np.isfinite(d) & (d > 0)
    ok &= np.abs(d - proj.depth) <= tolerance * np.where(ok, d, 1.0)
    if mask is not None:
        ok &= np.asarray(mask, bool)[r, c]
    rgb = img[r, c, :3]
    if fallback is None:
        fallback = rgb[ok].mean(0) if ok.any() else np.array([160.0, 160.0, 160.0])
    colors = np.where(ok[:, None], rgb, np.asarray(fallback, float)[None, :3]).astype(np.uint8)
    alpha = np.full((len(colors), 1), 255, dtype=np.uint8)
    return VertexColors(np.concatenate([colors, alpha], axis=1), ok)


__all__ = ["VertexColors", "occupancy_to_mesh", "project_vertex_colors"]
