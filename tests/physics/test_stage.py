"""The physics stage on the hand-made scene of conftest.py (a box sunk 2 cm into the floor, two
boxes overlapping by 3 cm): every box comes out on the true floor, no pair overlaps, and the
visible pixels move by less than a pixel. Each property is measured independently of the
stage: the floor from the scene's construction, overlaps by sampling points inside the posed
meshes (trimesh), image motion by projecting the moved pixel points with the pinhole model."""

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from mirascene.physics import PhysicsObject, physics_preset, run_physics
from mirascene.physics.types import FLOOR


def _posed(mesh, pose):
    out = mesh.copy()
    out.apply_transform(pose.matrix)
    return out


def _overlap_share(a: trimesh.Trimesh, b: trimesh.Trimesh, count: int = 20000) -> float:
    """Shared volume over the smaller one's, by uniform samples inside the smaller mesh."""
    small, big = (a, b) if a.volume <= b.volume else (b, a)
    lo, hi = small.bounds
    rng = np.random.default_rng(0)
    p = rng.uniform(lo, hi, size=(count, 3))
    inside = small.contains(p)
    return float(big.contains(p[inside]).mean())


def _project(points, K):
    """The pinhole of docs/conventions.md: ``u = cx + fx X / -Z``, ``v = cy - fy Y / -Z``."""
    d = -points[:, 2]
    return np.stack([K[0, 2] + K[0, 0] * points[:, 0] / d, K[1, 2] - K[1, 1] * points[:, 1] / d], 1)


def test_the_sunk_and_overlapping_boxes_need_fixing(boxes_scene):
    """The premise: before the stage the first box is 2 cm under the floor, the others overlap."""
    s = boxes_scene
    n, d = s["floor"]
    meshes = [_posed(m, p) for m, p in zip(s["meshes"], s["poses"])]
    low = [float((m.vertices @ n + d).min()) for m in meshes]
    assert low[0] == pytest.approx(-0.02, abs=1e-6)
    assert _overlap_share(meshes[1], meshes[2]) > 0.05  # 3 cm of 40 cm: 7.5 %


def test_the_floor_is_the_scene_floor(settled, boxes_scene):
    n, d = boxes_scene["floor"]
    f = settled.floor
    assert f.ok and f.source == "pixels"
    assert np.degrees(np.arccos(np.clip(np.dot(f.normal, n), -1, 1))) < 0.1
    assert abs(f.offset - d) < 1e-3


def test_every_box_rests_on_the_floor(settled, boxes_scene):
    """Lowest vertex on the true floor to 1 mm, upright (box +Z along the normal)."""
    s = boxes_scene
    n, d = s["floor"]
    for a, mesh in zip(settled.adjustments, s["meshes"]):
        assert a.status == "adjusted" and a.support == FLOOR
        v = _posed(mesh, a.adjusted).vertices
        assert abs(float((v @ n + d).min())) < 1e-3
        assert a.adjusted.rotation[:, 2] @ n > np.cos(np.radians(0.1))
    assert settled.adjustments[0].gap == pytest.approx(-0.02, abs=1e-3)


def test_no_pair_overlaps(settled, boxes_scene):
    """Overlap volume below 0.1 % of the smaller box for every pair, by sampling."""
    meshes = [_posed(m, a.adjusted) for m, a in zip(boxes_scene["meshes"], settled.adjustments)]
    for i in range(len(meshes)):
        for j in range(i + 1, len(meshes)):
            assert _overlap_share(meshes[i], meshes[j]) < 1e-3, (i, j)
    assert max(a.overlap_after for a in settled.adjustments) < 1e-3


def test_visible_pixels_move_less_than_a_pixel(settled, boxes_scene):
    """The mask pixels (3 px or more from another object's mask), moved with their object from
    the fitted to the adjusted pose, land within 1 px of where the image shows them; the
    stage's own report agrees."""
    s = boxes_scene
    K = s["camera"].intrinsics
    masks = np.asarray(s["masks"], bool)
    for k, a in enumerate(settled.adjustments):
        others = masks[np.arange(len(masks)) != k].any(axis=0)
        far = ndimage.distance_transform_edt(~others) >= 3
        keep = masks[k] & s["valid"] & far
        i, j = np.nonzero(keep)
        pixels = np.stack([j + 0.5, i + 0.5], axis=1)
        p = s["pcm"][keep].astype(np.float64)
        assert np.abs(_project(p, K) - pixels).max() < 1e-2  # the point map is the image's
        moved = a.adjusted.apply(a.original.inverse().apply(p))
        motion = np.linalg.norm(_project(moved, K) - pixels, axis=1)
        assert motion.max() < 1.0, (k, motion.max())
        assert a.reprojection_max_px < 1.0
        assert a.reprojection_mean_px == pytest.approx(
            np.linalg.norm(_project(moved, K) - _project(p, K), axis=1).mean(), rel=0.2
        )


def test_an_unplaced_object_is_skipped(boxes_scene):
    s = boxes_scene
    objects = [PhysicsObject(s["meshes"][0], s["poses"][0]), None, None]
    r = run_physics(
        s["pcm"], s["valid"], s["masks"], s["camera"].intrinsics, objects, physics_preset("tiny")
    )
    assert [a.status for a in r.adjustments] == ["adjusted", "skipped", "skipped"]
    assert r.adjustments[1].adjusted is None and r.pose(1) is None
