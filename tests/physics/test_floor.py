"""The floor of generated cases: the plane ``z = 0`` of the world, known from the case's
camera-to-world matrix, is recovered from the depth to within 1 degree and 1 % of the scene
size, with exact depth and with depth noise; a user's floor mask is used when given."""

import numpy as np
import pytest

from mirascene.assets import AssetLibrary
from mirascene.data.config import data_preset
from mirascene.data.generate import generate
from mirascene.depth import load_case_depth
from mirascene.formats.cases import find_cases, read_case
from mirascene.geometry.camera import unproject_depth
from mirascene.physics import FloorConfig, estimate_floor, floor_mesh, physics_preset


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """Two generated scenes: ``(case, depth)`` each."""
    out = tmp_path_factory.mktemp("floor")
    library = AssetLibrary(sources=("procedural",))
    generate("scenes", out, 2, data_preset("tiny"), library, seed=3, progress=False)
    return [(read_case(c), load_case_depth(c)) for c in find_cases(out / "cases")]


def _true_floor(case):
    """World ``z = 0`` in the camera frame: ``n = R_c2w^T e_z``, ``d = t_c2w . e_z``."""
    return case.c2w[2, :3], float(case.c2w[2, 3])


def _errors(floor, case, points):
    """(angle in degrees, plane distance over the scene size at the objects' points)."""
    n, d = _true_floor(case)
    angle = np.degrees(np.arccos(np.clip(np.dot(floor.normal, n), -1.0, 1.0)))
    # the planes' distance where the objects stand: their feet on the true floor
    feet = points - np.outer(points @ n + d, n)
    gap = np.abs(floor.signed_distance(feet)).max()
    return angle, gap / floor.scene_size


@pytest.mark.parametrize("noise", [0.0, 0.005])
def test_the_floor_is_recovered(cases, noise):
    """Depth noise ``sigma = noise x d`` (Gaussian, per pixel): within 1 degree and 1 %."""
    rng = np.random.default_rng(1)
    for case, depth in cases:
        d = depth.depth.astype(np.float64)
        d = d * (1 + noise * rng.standard_normal(d.shape))
        pcm = unproject_depth(np.where(depth.valid, d, np.nan), depth.camera.intrinsics)
        floor = estimate_floor(pcm, depth.valid, case.masks, physics_preset("tiny").floor)
        assert floor.ok and floor.source == "pixels"
        assert floor.offset > 0  # oriented towards the camera
        objects = pcm[case.masks.any(axis=0) & depth.valid]
        angle, gap = _errors(floor, case, objects)
        assert angle < 1.0 and gap < 0.01, (angle, gap)
        size = np.linalg.norm(np.ptp(objects, axis=0))
        assert floor.scene_size == pytest.approx(size, rel=0.2)  # 1st-99th percentile box


def test_a_floor_mask_is_used(cases):
    case, depth = cases[0]
    mask = ~case.masks.any(axis=0)
    mask[: mask.shape[0] // 2] = False  # the lower half only
    floor = estimate_floor(depth.pcm, depth.valid, case.masks, FloorConfig(), floor_mask=mask)
    assert floor.ok and floor.source == "mask"
    assert floor.candidates == int((mask & depth.valid).sum())
    angle, gap = _errors(floor, case, depth.pcm[case.masks.any(axis=0) & depth.valid])
    assert angle < 1.0 and gap < 0.01
    with pytest.raises(ValueError, match="floor mask"):
        estimate_floor(depth.pcm, depth.valid, case.masks, floor_mask=mask[1:])


def test_too_few_pixels_is_no_floor(cases):
    case, depth = cases[0]
    everything = np.ones((1, *case.masks.shape[1:]), bool)
    floor = estimate_floor(depth.pcm, depth.valid, everything)
    assert not floor.ok and floor.status == "insufficient"


def test_the_floor_mesh_lies_in_the_plane(cases):
    case, depth = cases[0]
    floor = estimate_floor(depth.pcm, depth.valid, case.masks)
    centre = depth.pcm[case.masks[0] & depth.valid].mean(axis=0)
    mesh = floor_mesh(floor, centre, 2.0)
    assert np.abs(floor.signed_distance(mesh.vertices)).max() < 1e-9
    assert np.allclose(mesh.face_normals, floor.normal, atol=1e-9)  # facing the camera side
    assert mesh.area == pytest.approx(16.0)
