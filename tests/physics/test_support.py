"""Support and overlaps without rendering: boxes over the floor ``z = 0`` (camera frame = floor
frame here), checked against the boxes' closed-form extents."""

import numpy as np
import pytest
import trimesh

from mirascene.geometry.transforms import rotation_between
from mirascene.geometry.types import Sim3
from mirascene.physics import FLOOR, Floor, PenetrationConfig, PhysicsObject, SupportConfig
from mirascene.physics.penetration import resolve_overlaps
from mirascene.physics.solids import make_solid
from mirascene.physics.support import settle

SIDE = 0.9  # canonical box side
FLOOR_Z = Floor((0.0, 0.0, 1.0), 0.0, "ok", "pixels", 100, 100, 0.01, 2.0, 0.0)


def _setup(poses, resolution=32):
    mesh = trimesh.creation.box((SIDE,) * 3)
    objects = [PhysicsObject(mesh, p) for p in poses]
    return objects, [make_solid(mesh, resolution, 3000, seed=k) for k in range(len(poses))]


def _bottom_top(pose):
    z = pose.apply(trimesh.creation.box((SIDE,) * 3).vertices)[:, 2]
    return z.min(), z.max()


def test_a_box_floating_over_another_comes_down_onto_it():
    """Box 1 hovers 3 cm over box 0 (which is 1 cm above the floor): box 0 goes to the floor,
    box 1 onto box 0 (within one voxel, ``s / N``), both supported as stated."""
    s = 0.5  # 0.45 m boxes
    h = s * SIDE
    lower = Sim3(s, np.eye(3), np.array([0.0, 0.0, h / 2 + 0.01]))
    upper = Sim3(s, np.eye(3), np.array([0.05, 0.0, 1.5 * h + 0.04]))
    objects, solids = _setup([lower, upper])
    out = settle(objects, solids, FLOOR_Z, SupportConfig())
    assert out[0].support == FLOOR and out[0].gap == pytest.approx(0.01, abs=1e-9)
    assert out[1].support == "object_000"
    b0, t0 = _bottom_top(out[0].pose)
    b1, _ = _bottom_top(out[1].pose)
    assert b0 == pytest.approx(0.0, abs=1e-9)
    assert b1 - t0 == pytest.approx(0.0, abs=1e-6)  # in contact, not inside


def test_a_box_sunk_into_another_comes_out_onto_it():
    """Box 1 sunk 4 cm into box 0 (on the floor): lifted until it rests on top of it."""
    s = 0.5
    h = s * SIDE
    lower = Sim3(s, np.eye(3), np.array([0.0, 0.0, h / 2]))
    upper = Sim3(s, np.eye(3), np.array([0.05, 0.0, 1.5 * h - 0.04]))
    objects, solids = _setup([lower, upper])
    out = settle(objects, solids, FLOOR_Z, SupportConfig())
    assert out[1].support == "object_000" and out[1].gap == pytest.approx(-0.04, abs=1e-6)
    assert _bottom_top(out[1].pose)[0] - _bottom_top(out[0].pose)[1] == pytest.approx(0, abs=1e-6)


def test_a_tilted_box_is_stood_upright_and_a_far_one_left_alone():
    """Tilted 5 degrees: turned upright (within ``max_upright_deg``); tilted 30: left tilted;
    a box 0.5 m up with nothing under it has no support and does not move."""
    s = 0.5
    tilt5 = rotation_between(np.array([0, 0, 1.0]), np.array([np.sin(0.087), 0, np.cos(0.087)]))
    tilt30 = rotation_between(np.array([0, 0, 1.0]), np.array([0.5, 0, np.cos(np.pi / 6)]))
    poses = [
        Sim3(s, tilt5, np.array([0.0, 0.0, 0.3])),
        Sim3(s, tilt30, np.array([2.0, 0.0, 0.35])),
        Sim3(s, np.eye(3), np.array([-2.0, 0.0, 0.8])),
    ]
    objects, solids = _setup(poses)
    out = settle(objects, solids, FLOOR_Z, SupportConfig(max_upright_deg=12.0))
    assert out[0].upright and out[0].pose.rotation[:, 2] @ [0, 0, 1] == pytest.approx(1.0)
    assert not out[1].upright and out[1].support == FLOOR
    assert _bottom_top(out[0].pose)[0] == pytest.approx(0.0, abs=1e-9)
    assert _bottom_top(out[1].pose)[0] == pytest.approx(0.0, abs=1e-9)
    assert out[2].support is None and out[2].pose is poses[2]


def test_overlapping_boxes_are_parted_along_the_floor():
    """Two boxes on the floor sharing 5 cm along x: parted by a move in the floor plane (their
    heights unchanged), the closed-form overlap of the axis-aligned boxes is then zero."""
    s = 0.5
    h = s * SIDE
    poses = [
        Sim3(s, np.eye(3), np.array([0.0, 0.0, h / 2])),
        Sim3(s, np.eye(3), np.array([h - 0.05, 0.0, h / 2])),
    ]
    _, solids = _setup(poses)
    K = np.array([[100.0, 0, 64], [0, 100.0, 64], [0, 0, 1]])
    # visible points: the boxes' front faces seen by a camera looking along -y (points at y<0)
    visible = [p.apply(np.array([[0, -0.45, z] for z in np.linspace(-0.4, 0.4, 5)])) for p in poses]
    visible = [v + np.array([0, 0, -5.0]) for v in visible]  # in front of the camera (z < 0)
    parted = resolve_overlaps(solids, poses, visible, K, FLOOR_Z, PenetrationConfig(resolution=32))
    a, b = parted.poses
    assert parted.moves >= 1 and parted.scalings == 0
    assert a.translation[2] == pytest.approx(h / 2) and b.translation[2] == pytest.approx(h / 2)
    lo_a, hi_a = a.translation - h / 2, a.translation + h / 2
    lo_b, hi_b = b.translation - h / 2, b.translation + h / 2
    shared = np.clip(np.minimum(hi_a, hi_b) - np.maximum(lo_a, lo_b), 0, None).prod()
    assert shared < 1e-3 * h**3
    assert max(parted.overlap) <= PenetrationConfig().max_overlap
