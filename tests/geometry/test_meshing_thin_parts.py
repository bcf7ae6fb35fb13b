"""Meshing keeps thin parts: one-voxel sheets, lines and points, and procedural furniture.

Two reference surfaces for the furniture: the voxelised one, the centres of the occupied surface
voxels of ``voxelize(mesh, N)`` (the occupancy target itself), and the original mesh surface
(20000 area-uniform samples drawn by trimesh). Distances to the output mesh are measured
to a lattice of samples on its triangles (every surface point within ``h / 4`` of a sample), so
they over-estimate the true point-to-mesh distance by at most ``h / 4`` (``h / 8`` for the
small grids).
"""

import numpy as np
import pytest
import trimesh
from scipy.ndimage import binary_fill_holes, gaussian_filter
from scipy.spatial import cKDTree
from scipy.stats import norm
from skimage.measure import marching_cubes

from mirascene.assets.procedural import make_procedural
from mirascene.geometry.meshing import occupancy_to_mesh
from mirascene.geometry.voxels import occupancy_to_points, surface_samples, voxelize


def distances_to_mesh(points, verts, faces, n: int, per_voxel: int = 4) -> np.ndarray:
    """Distance in voxels from each point to a lattice sampling of the triangles (every
    surface point within ``1 / per_voxel`` voxels of a sample)."""
    samples = surface_samples(verts[faces], 1.0 / (per_voxel * n))
    return cKDTree(samples).query(points)[0] * n


def voxel_bounds(occ: np.ndarray) -> np.ndarray:
    """``(2, 3)`` bounds of the occupied voxel cubes."""
    n, idx = occ.shape[0], np.argwhere(occ)
    return np.stack([idx.min(0) / n - 0.5, (idx.max(0) + 1) / n - 0.5])


def thin_grids(n: int = 32) -> dict[str, np.ndarray]:
    grids = {name: np.zeros((n, n, n), bool) for name in ("sheet", "line", "point")}
    grids["sheet"][16, 4:28, 4:28] = True
    grids["line"][16, 16, 4:28] = True
    grids["point"][16, 16, 16] = True
    return grids


def test_smoothing_alone_erases_one_voxel_sheets_and_lines():
    # The problem being fixed, against the closed form: a sheet smoothed by sigma = 0.8 peaks
    # near 2 Phi(0.5 / 0.8) - 1 = 0.47 and a line near its square, both below the level 0.7.
    grids = thin_grids()
    sheet = gaussian_filter(grids["sheet"].astype(float), 0.8).max()
    line = gaussian_filter(grids["line"].astype(float), 0.8).max()
    closed = 2 * norm.cdf(0.5 / 0.8) - 1
    assert sheet == pytest.approx(closed, abs=0.04) and sheet < 0.7
    assert line == pytest.approx(closed**2, abs=0.04) and line < 0.7


@pytest.mark.parametrize("name", ["sheet", "line", "point"])
def test_one_voxel_structures_survive(name):
    n = 32
    occ = thin_grids(n)[name]
    mesh = occupancy_to_mesh(occ)
    assert len(mesh.faces) > 0 and mesh.is_watertight and mesh.volume > 0
    d = distances_to_mesh(occupancy_to_points(occ), mesh.vertices, mesh.faces, n, 8)
    assert d.max() <= 0.5  # every voxel centre lies on a thin slab, tube or blob around it
    # the mesh stays within the voxels' own cubes, and reaches to within one voxel of them
    lo, hi = voxel_bounds(occ)
    assert np.all(mesh.bounds[0] >= lo - 1e-9) and np.all(mesh.bounds[1] <= hi + 1e-9)
    assert np.all(mesh.bounds[0] - lo <= 1.0 / n) and np.all(hi - mesh.bounds[1] <= 1.0 / n)
    thickness = mesh.extents.min() * n  # a real slab / tube, not a zero-volume sliver
    assert 0.3 < thickness < 1.0


@pytest.mark.parametrize("n", [32, 64])
@pytest.mark.parametrize("family", ["lamp", "table", "chair"])
def test_procedural_furniture_keeps_its_surface_and_extents(family, n):
    for seed in range(3):
        source = make_procedural(family, seed).mesh
        occ = voxelize(source, n)
        mesh = occupancy_to_mesh(occ)
        truth = trimesh.sample.sample_surface(source, 20000, seed=seed)[0]
        for ref in (occupancy_to_points(occ), truth):
            d = distances_to_mesh(ref, mesh.vertices, mesh.faces, n)
            assert np.mean(d <= 1.5) >= 0.95, (family, seed, n, np.mean(d <= 1.5))
        # the extents of the mesh match those of the voxels to within one voxel, per side
        gap = np.abs(mesh.bounds - voxel_bounds(occ)) * n
        assert gap.max() <= 1.0, (family, seed, n, gap)


def test_the_furniture_check_rejects_smoothing_alone():
    # The same measure on the smoothed-only surface (the former mesher) fails for a 32^3 lamp:
    # the pole and the base vanish, only the shade is left.
    n = 32
    occ = voxelize(make_procedural("lamp", 0).mesh, n)
    field = gaussian_filter(np.pad(binary_fill_holes(occ), 2).astype(np.float32), 0.8)
    verts, faces, _, _ = marching_cubes(field, level=0.7)
    d = distances_to_mesh(occupancy_to_points(occ), (verts - 1.5) / n - 0.5, faces, n)
    assert np.mean(d <= 1.5) < 0.95
    extents = np.ptp(voxel_bounds(occ), axis=0)
    assert np.ptp((verts - 1.5) / n - 0.5, axis=0)[2] < extents[2] - 1.0 / n  # height lost
    assert np.all(occupancy_to_mesh(occ).extents >= extents - 1.0 / n)  # kept now
