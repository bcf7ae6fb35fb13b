"""Metrics on hand-computed cases."""

import numpy as np
import pytest

from mirascene.evaluate.metrics import aabb_iou, bounding_box, pose_error
from mirascene.geometry.transforms import rotation_z
from mirascene.types import Sim3


def test_aabb_iou_hand_cases():
    unit = np.array([[0, 0, 0], [1, 1, 1]], float)
    shifted = unit + [0.5, 0, 0]  # overlap 0.5, union 1.5
    assert aabb_iou(unit, unit) == pytest.approx(1.0)
    assert aabb_iou(unit, shifted) == pytest.approx(1 / 3)
    assert aabb_iou(unit, unit + 2) == 0.0
    inner = np.array([[0, 0, 0], [0.5, 0.5, 0.5]])
    assert aabb_iou(unit, inner) == pytest.approx(0.125)
    batch = aabb_iou(np.stack([unit, unit]), np.stack([shifted, inner]))
    np.testing.assert_allclose(batch, [1 / 3, 0.125])


def test_bounding_box():
    pts = np.array([[0, 1, 2], [-1, 5, 0], [3, 0, 1]], float)
    np.testing.assert_array_equal(bounding_box(pts), [[-1, 0, 0], [3, 5, 2]])


def test_pose_error_hand_case():
    pts = np.array([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]])
    truth = Sim3(2.0, np.eye(3), np.zeros(3))
    est = Sim3(2.2, rotation_z(np.deg2rad(10)), np.array([0.1, 0, 0]))
    e = pose_error(est, truth, pts)
    assert e.rotation_deg == pytest.approx(10.0)
    assert e.scale_rel == pytest.approx(0.1)
    assert e.translation_rel == pytest.approx(0.1 / (2 * np.sqrt(3)))
    same = pose_error(truth, truth, pts)
    assert same.box_iou == pytest.approx(1.0) and same.rotation_deg == pytest.approx(0, abs=1e-6)
