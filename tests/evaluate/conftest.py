"""Scenes shared by the protocol tests: two generated tiny cases (on disk and read back), and
an L-shape with a sphere under a level camera."""

import numpy as np
import pytest
import trimesh

from mirascene.assets import AssetLibrary
from mirascene.data.config import data_preset
from mirascene.data.generate import generate
from mirascene.formats.cases import find_cases, read_case
from mirascene.formats.glb import SceneObject
from mirascene.geometry.transforms import rotation_z
from mirascene.geometry.types import PinholeCamera, Sim3
from mirascene.render.environment import level_camera_pose


@pytest.fixture(scope="module")
def case_dirs(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_scenes")
    library = AssetLibrary(sources=("procedural",))
    generate("scenes", out, 2, data_preset("tiny"), library, progress=False)
    return find_cases(out / "cases")


@pytest.fixture(scope="module")
def cases(case_dirs):
    return [read_case(c) for c in case_dirs]


def _l_shape() -> trimesh.Trimesh:
    """An asymmetric canonical object inside [-0.5, 0.5]^3."""
    sizes = [(0.9, 0.25, 0.25), (0.25, 0.5, 0.25), (0.2, 0.2, 0.5)]
    parts = [trimesh.creation.box(size) for size in sizes]
    parts[1].apply_translation((0.3, 0.35, 0.0))
    parts[2].apply_translation((-0.35, 0.0, 0.3))
    return trimesh.util.concatenate(parts)


@pytest.fixture(scope="module")
def own_scene():
    """An L-shape and a sphere on a Z-up world floor under a level camera (pitch 0.3)."""
    w2c = level_camera_pose(1.5, 0.3).matrix
    world = [
        Sim3(0.8, rotation_z(0.4), np.array([-0.5, 3.0, 0.5])),
        Sim3(0.6, np.eye(3), np.array([0.6, 3.5, 0.3])),
    ]
    meshes = [_l_shape(), trimesh.creation.icosphere(3, radius=0.5)]
    objects = [
        SceneObject(f"object_{k:03d}", m, Sim3.from_matrix(w2c @ p.matrix))
        for k, (m, p) in enumerate(zip(meshes, world))
    ]
    return objects, PinholeCamera.from_fov(np.deg2rad(60), 128, 128), np.linalg.inv(w2c)
