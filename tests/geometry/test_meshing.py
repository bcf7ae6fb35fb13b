"""Marching cubes of occupancy grids against analytic shapes; vertex colours from a view."""

import numpy as np
import pytest
import trimesh

from mirascene.assets.types import PosedObject
from mirascene.geometry.meshing import occupancy_to_mesh, project_vertex_colors
from mirascene.geometry.types import PinholeCamera, Sim3
from mirascene.geometry.voxels import voxelize
from mirascene.render import Background, render


def test_sphere_volume_and_radius():
    n, r = 48, 0.35
    mesh = occupancy_to_mesh(voxelize(trimesh.creation.icosphere(4, radius=r), n))
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.05)
    radii = np.linalg.norm(mesh.vertices, axis=1)
    assert np.abs(radii - r).max() < 1.5 / n
    assert np.abs(mesh.vertices).max() <= 0.5


@pytest.mark.parametrize("n", [32, 40, 64])
def test_surface_voxels_of_a_box_give_back_the_box(n):
    ext = np.array([0.6, 0.4, 0.8])
    mesh = occupancy_to_mesh(voxelize(trimesh.creation.box(extents=ext), n))
    # surface voxels are one or two voxels thick (two where a face lies on a voxel boundary,
    # as at n = 40), so each face is known to within about three quarters of a voxel
    tol = 1.5 / n
    assert np.all(np.abs(mesh.extents - ext) <= tol)
    assert np.prod(ext - tol) <= mesh.volume <= np.prod(ext + tol)


def test_empty_and_bad_grids():
    assert len(occupancy_to_mesh(np.zeros((8, 8, 8), bool)).faces) == 0
    one = np.zeros((8, 8, 8), bool)
    one[4, 4, 4] = True
    assert len(occupancy_to_mesh(one).faces) > 0  # a lone voxel survives the smoothing
    with pytest.raises(ValueError, match="cubic"):
        occupancy_to_mesh(np.zeros((4, 4, 5), bool))


def test_vertex_colors_come_from_the_visible_side():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.4)
    pose = Sim3(1.0, np.eye(3), np.array([0.0, 0.0, -2.5]))
    cam = PinholeCamera.from_fov(np.deg2rad(40), 96, 96)
    res = render(
        [PosedObject(sphere, pose, np.array([0.9, 0.2, 0.1]))],
        cam,
        background=Background.plain((0, 0, 1)),
    )
    out = project_vertex_colors(sphere, pose, cam, res.rgb, res.depth, res.masks[0])
    front = sphere.vertices[:, 2] > 0.1  # facing the camera (+Z towards it)
    back = sphere.vertices[:, 2] < -0.1
    assert out.visible[front].mean() > 0.9 and not out.visible[back].any()
    seen = out.colors[out.visible, :3].astype(float)
    assert (seen[:, 0] > seen[:, 2]).all()  # red object, not the blue background
    assert (out.colors[back, :3] == out.colors[back, :3][0]).all()  # one fallback colour
