"""A hand-made scene for the physics tests: three boxes on a floor under a level camera, one
sunk 2 cm into the floor and two overlapping by 3 cm, rendered with its floor."""

import numpy as np
import pytest
import trimesh

from mirascene.assets.types import PosedObject
from mirascene.data.layout import compose
from mirascene.geometry.transforms import rotation_z
from mirascene.geometry.types import PinholeCamera, Sim3
from mirascene.physics import PhysicsObject, physics_preset, run_physics
from mirascene.render import ground_plane, render
from mirascene.render.environment import level_camera_pose

BOX = 0.4
"""Side of each box in scene units (metres)."""
CANONICAL = 0.9
"""Side of the canonical box mesh."""
SINK = 0.02
OVERLAP = 0.03


def box_world_poses() -> list[Sim3]:
    s = BOX / CANONICAL
    h = BOX / 2
    return [
        Sim3(s, rotation_z(0.3), np.array([-0.45, 3.0, h - SINK])),  # sunk 2 cm
        Sim3(s, np.eye(3), np.array([0.25, 3.3, h])),
        Sim3(s, np.eye(3), np.array([0.25 + BOX - OVERLAP, 3.3, h])),  # 3 cm into the one before
    ]


@pytest.fixture(scope="module")
def boxes_scene():
    """``dict`` with the camera, world-to-camera, meshes, camera-frame poses and the render."""
    w2c = level_camera_pose(1.2, 0.35)
    camera = PinholeCamera.from_fov(np.deg2rad(60), 128, 128)
    mesh = trimesh.creation.box((CANONICAL,) * 3)
    poses = [compose(w2c, p) for p in box_world_poses()]
    floor = PosedObject(ground_plane(size=30.0), w2c, np.array([0.6, 0.6, 0.6]))
    res = render([PosedObject(mesh, p) for p in poses], camera, environment=[floor])
    normal = w2c.rotation @ np.array([0.0, 0.0, 1.0])
    offset = -float(normal @ w2c.translation)
    return {
        "camera": camera,
        "w2c": w2c,
        "meshes": [mesh.copy() for _ in poses],
        "poses": poses,
        "depth": res.depth,
        "pcm": np.nan_to_num(res.pcm),
        "valid": res.depth > 0,
        "masks": res.masks,
        "floor": (normal, offset),
        "box": BOX,
    }


@pytest.fixture(scope="module")
def settled(boxes_scene):
    """The physics stage (``tiny`` preset) run on :func:`boxes_scene`: a ``PhysicsResult``."""
    s = boxes_scene
    objects = [PhysicsObject(m, p) for m, p in zip(s["meshes"], s["poses"])]
    return run_physics(
        s["pcm"], s["valid"], s["masks"], s["camera"].intrinsics, objects, physics_preset("tiny")
    )
