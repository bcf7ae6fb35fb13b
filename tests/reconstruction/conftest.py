"""Shared inputs of the reconstruction tests."""

import numpy as np
import pytest

from mirascene.depth import DepthMap, make_camera
from mirascene.geometry.crop import crop_object
from mirascene.reconstruction.pipeline import SceneInput

SIZE = 48
"""Side of the :func:`plane_scene` image."""


def plane_scene(objects: int = 1):
    """``(SceneInput, ObjectCrop)``: ``objects`` objects with one and the same mask (so the
    same crop) in front of a tilted plane, in a ``SIZE x SIZE`` random image."""
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    mask = np.zeros((SIZE, SIZE), bool)
    mask[12:36, 10:34] = True
    depth = (1.5 + np.linspace(0.0, 0.6, SIZE, dtype=np.float32))[None].repeat(SIZE, 0)
    camera = make_camera(SIZE, SIZE, fov_deg=60)
    masks = np.stack([mask] * objects)
    scene = SceneInput(image, masks, DepthMap(depth, depth > 0, camera, "test"))
    return scene, crop_object(image, mask, 32, 1.2)


@pytest.fixture
def one_object_scene():
    return plane_scene(1)


@pytest.fixture
def twin_scene():
    return plane_scene(2)
