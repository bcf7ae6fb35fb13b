"""Canonical occupancy grids: index convention, surface voxels, filled volume."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from mirascene.geometry.voxels import (
    occupancy_to_points,
    points_to_voxels,
    surface_samples,
    voxel_centers,
    voxelize,
    yaw_symmetry_fits,
)

N = 64
H = 1.0 / N


def test_centre_convention_hand_case():
    c = voxel_centers(4)
    assert c.shape == (4, 4, 4, 3)
    np.testing.assert_allclose(c[0, 1, 3], [-0.375, -0.125, 0.375])
    np.testing.assert_allclose(voxel_centers(2)[1, 0, 1], [0.25, -0.25, 0.25])
    idx = points_to_voxels([[0.1, -0.3, 0.49], [0.5, -0.5, 0.0], [0.6, 0.0, 0.0]], 4)
    np.testing.assert_array_equal(
        idx, [[2, 0, 3], [3, 0, 2]]
    )  # upper face clipped, outside dropped


def test_tiny_triangle_marks_its_voxel():
    n = 8
    centre = voxel_centers(n)[1, 2, 6]
    tri = centre + 0.01 * np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    occ = voxelize(trimesh.Trimesh(tri, [[0, 1, 2]], process=False), n)
    assert occ.sum() == 1 and occ[1, 2, 6]


def test_points_round_trip():
    rng = np.random.default_rng(0)
    occ = rng.random((8, 8, 8)) < 0.2
    pts = occupancy_to_points(occ)
    np.testing.assert_allclose(pts, voxel_centers(8)[occ])
    back = np.zeros_like(occ)
    back[tuple(points_to_voxels(pts, 8).T)] = True
    np.testing.assert_array_equal(back, occ)


def test_lattice_spacing():
    tri = np.array([[[0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.2, 0.0]]])
    pts = surface_samples(tri, 0.01)
    # every sample lies on the triangle (z = 0, barycentric coordinates >= 0) ...
    assert np.all(pts[:, 2] == 0) and np.all(pts[:, :2] >= -1e-12)
    assert np.all(pts[:, 0] / 0.3 + pts[:, 1] / 0.2 <= 1 + 1e-9)
    # ... the corners are samples, and every point of the triangle is within the spacing
    for corner in tri[0]:
        assert np.linalg.norm(pts - corner, axis=1).min() < 1e-12
    probe = np.random.default_rng(1).dirichlet((1, 1, 1), 2000) @ tri[0]
    d = np.linalg.norm(probe[:, None] - pts[None], axis=2).min(1)
    assert d.max() <= 0.01
    # the lattice runs along the two shorter edges: about (0.3 / s) (0.2 / s) / 2 samples,
    # not the (0.36 / s)^2 / 2 of a lattice stepped by the longest edge
    assert len(pts) < 0.6 * (37 + 1) * (37 + 2) / 2


def test_thin_triangles_are_sampled_cheaply():
    tri = np.array([[[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.5, 0.001, 0.0]]])
    pts = surface_samples(tri, 0.001)
    assert len(pts) < 5 * 501  # a strip of samples, not a 500 x 500 lattice
    probe = np.random.default_rng(2).dirichlet((1, 1, 1), 500) @ tri[0]
    assert np.linalg.norm(probe[:, None] - pts[None], axis=2).min(1).max() <= 0.001


@pytest.fixture(scope="module")
def sphere():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=0.4)
    inradius = np.abs(np.einsum("ij,ij->i", mesh.face_normals, mesh.triangles[:, 0])).min()
    return mesh, float(inradius), voxelize(mesh, N), voxelize(mesh, N, fill=True)


def test_sphere_volume(sphere):
    _, _, surf, filled = sphere
    volume = 4.0 / 3.0 * np.pi * 0.4**3
    # surface voxels straddle the surface, so about half of their volume is inside
    estimate = (filled.sum() - surf.sum() / 2) * H**3
    assert estimate == pytest.approx(volume, rel=0.02)
    assert filled.sum() * H**3 > volume  # the filled grid covers the solid
    assert (surf <= filled).all()


def test_sphere_inclusions(sphere):
    _, inradius, surf, filled = sphere
    r = np.linalg.norm(voxel_centers(N), axis=-1)
    half_diag = np.sqrt(3) / 2 * H
    assert filled[r < inradius].all()  # a centre inside the solid is occupied
    assert not filled[r > 0.4 + half_diag].any()  # an occupied voxel touches the solid
    # a surface voxel holds a surface point, whose radius lies in [inradius, 0.4]
    assert (r[surf] >= inradius - half_diag).all() and (r[surf] <= 0.4 + half_diag).all()


def test_sphere_surface_count(sphere):
    _, _, surf, _ = sphere
    area = 4 * np.pi * 0.4**2
    # a plane with unit normal n crosses about (|nx| + |ny| + |nz|) / h^2 voxels per unit area,
    # between 1 and sqrt(3); the mean over a sphere is 1.5
    ratio = surf.sum() * H**2 / area
    assert 1.0 < ratio < 1.8


def test_axis_aligned_cube_exact():
    side = 39 * H  # faces at +-19.5 h: through the middle of voxel layers 12 and 51
    surf = voxelize(trimesh.creation.box(extents=(side, side, side)), N)
    filled = voxelize(trimesh.creation.box(extents=(side, side, side)), N, fill=True)
    block = np.zeros((N, N, N), dtype=bool)
    block[12:52, 12:52, 12:52] = True
    inner = np.zeros_like(block)
    inner[13:51, 13:51, 13:51] = True
    np.testing.assert_array_equal(filled, block)
    np.testing.assert_array_equal(surf, block & ~inner)


def test_rotated_cube_volume():
    box = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    box.apply_transform(trimesh.transformations.euler_matrix(0.3, 0.5, 0.7))
    surf, filled = voxelize(box, N), voxelize(box, N, fill=True)
    assert (filled.sum() - surf.sum() / 2) * H**3 == pytest.approx(0.125, rel=0.02)
    assert surf.sum() * H**2 / 1.5 > 1.0  # area 6 * 0.5^2 = 1.5


def test_open_surface_encloses_nothing():
    tube = trimesh.creation.cylinder(radius=0.3, height=0.6, sections=48)
    keep = np.abs(tube.face_normals[:, 2]) < 0.5  # drop the caps
    open_tube = trimesh.Trimesh(tube.vertices, tube.faces[keep], process=False)
    np.testing.assert_array_equal(voxelize(open_tube, 32, fill=True), voxelize(open_tube, 32))
    assert voxelize(tube, 32, fill=True).sum() > voxelize(tube, 32).sum()


def test_deterministic_and_clipped():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.7)  # partly outside the cube
    a, b = voxelize(mesh, 32), voxelize(mesh, 32)
    np.testing.assert_array_equal(a, b)
    assert a.any() and a.dtype == bool and a.shape == (32, 32, 32)
    assert voxelize(trimesh.Trimesh(), 8).sum() == 0


def test_bad_resolution():
    with pytest.raises(ValueError, match="resolution"):
        voxel_centers(0)
    with pytest.raises(ValueError, match="resolution"):
        voxelize(trimesh.creation.box(), 2.5)


# --- yaw symmetry -------------------------------------------------------------------------------


def _grid(n: int, inside) -> np.ndarray:
    c = voxel_centers(n)
    return inside(c[..., 0], c[..., 1], c[..., 2])


def test_yaw_symmetry_of_a_cylinder_a_square_box_and_a_chair():
    """A solid of revolution maps onto itself under every turn; a box with a square footprint
    under the quarter turns and not at 45 deg; a seat with a back on one side only near the
    identity; the slow reference: each occupied centre turned and looked up one by one."""
    n, angles = 32, 72
    cyl = _grid(n, lambda x, y, z: (x**2 + y**2 < 0.35**2) & (np.abs(z) < 0.4))
    box = _grid(n, lambda x, y, z: (np.abs(x) < 0.3) & (np.abs(y) < 0.3) & (np.abs(z) < 0.2))
    seat = (np.abs(_grid(n, lambda x, y, z: x)) < 0.3) & (np.abs(_grid(n, lambda x, y, z: y)) < 0.3)
    chair = (seat & (np.abs(_grid(n, lambda x, y, z: z)) < 0.05)) | (
        seat & (_grid(n, lambda x, y, z: y) > 0.22) & (_grid(n, lambda x, y, z: z) > 0.0)
    )
    fc, fb, fh = (yaw_symmetry_fits(g, angles) for g in (cyl, box, chair))
    assert fc.min() > 0.99 and fb[0] == fh[0] == 1.0
    assert all(fb[k] == pytest.approx(1.0) for k in (18, 36, 54))  # the quarter turns
    assert fb[9] < 0.98  # 45 deg
    near = {0, 1, 2, angles - 2, angles - 1}  # within 10 deg: the one-voxel tolerance
    assert all(fh[k] < 0.95 for k in range(angles) if k not in near)
    assert set(np.flatnonzero(fh >= 0.98)) <= near
    grown = ndimage.binary_dilation(chair)
    p = occupancy_to_points(chair)
    for k in (5, 18, 36):
        t = 2 * np.pi * k / angles
        q = p @ np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]]).T
        hits = []
        for v in q:
            i = np.floor((v + 0.5) * n).astype(int)
            hits.append(bool((i >= 0).all() and (i < n).all() and grown[tuple(i)]))
        assert fh[k] == pytest.approx(np.mean(hits), abs=2.0 / len(p))
    assert (yaw_symmetry_fits(np.zeros((8, 8, 8), bool), 12) == 1).all()
