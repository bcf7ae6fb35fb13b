"""Pairing by object id: node names give the ids, predictions and CCM rows meet their
ground-truth objects by id whatever their order, and missing ids are objects not placed."""

import numpy as np
import pytest

from mirascene.assets.types import PosedObject
from mirascene.evaluate.correspondence import evaluate_correspondence
from mirascene.evaluate.pairing import object_id, object_ids, pair_objects
from mirascene.formats.glb import SceneObject
from mirascene.geometry.types import Sim3
from mirascene.render import render


class _Named:
    def __init__(self, name):
        self.name = name


def test_object_ids_come_from_node_names():
    assert [object_id(n) for n in ("object_007", "geometry_12", "object_x", None)] == [
        7,
        12,
        None,
        None,
    ]
    # an unnamed object (or one with another name) has its position as id
    assert object_ids([_Named("object_004"), object(), None, _Named("chair")]) == [4, 1, None, 3]
    with pytest.raises(ValueError, match=r"prediction: repeated object ids \[2\]"):
        object_ids([_Named("object_002"), _Named("geometry_2")], "prediction")


def test_pair_objects_reorders_and_leaves_gaps():
    gt = [_Named(f"object_{k:03d}") for k in range(4)]
    pred = [_Named("geometry_3"), _Named("object_001")]
    assert pair_objects(pred, gt) == [None, pred[1], None, pred[0]]
    assert pair_objects([None, gt[1], None], gt) == [None, gt[1], None, None]
    with pytest.raises(ValueError, match=r"ids \[5\] are not in the ground truth"):
        pair_objects([_Named("object_005")], gt)


def _ccm(objects, cam):
    r = render([PosedObject(o.mesh, o.pose) for o in objects], cam)
    return r.ccm, r.ccm_valid


def test_correspondence_settings(own_scene):
    objects, cam, _ = own_scene
    ccm, valid = _ccm(objects, cam)
    same = evaluate_correspondence(objects, objects, cam, ccm, valid)
    for r in same:
        assert r.iou_2d == 1.0 and r.mesh_gt.chamfer == 0.0 and r.mesh_gt.f_scores == (1.0, 1.0)
        assert r.ccm_gt.chamfer < 1e-6 and r.ccm_gt.f_at(0.01) == 1.0  # float32 CCM
        assert r.ccm_mesh.chamfer < 1e-6 and r.placed
    shift = lambda p: Sim3(p.scale, p.rotation, p.translation + [0.05, 0, 0])
    moved = [SceneObject(o.name, o.mesh, shift(o.pose)) for o in objects]
    for r in evaluate_correspondence(moved, objects, cam, ccm, valid):
        assert r.mesh_gt.chamfer > 0.01 and r.iou_2d < 1 and r.ccm_gt.chamfer > 0.01
    assert evaluate_correspondence(objects, objects, cam)[0].ccm_gt is None


def test_correspondence_pairs_by_id_not_position(own_scene):
    objects, cam, _ = own_scene
    ccm, valid = _ccm(objects, cam)
    ordered = evaluate_correspondence(objects, objects, cam, ccm, valid)
    # predictions and CCM rows both reversed, the rows' ids given: the same result per object
    flipped = evaluate_correspondence(
        objects[::-1], objects, cam, ccm[::-1], valid[::-1], ccm_ids=[1, 0]
    )
    assert [r.index for r in flipped] == [0, 1]
    for a, b in zip(ordered, flipped):
        assert (a.iou_2d, a.mesh_gt, a.ccm_gt, a.ccm_mesh) == (
            b.iou_2d,
            b.mesh_gt,
            b.ccm_gt,
            b.ccm_mesh,
        )
    # the same reversal paired by position would score each object against the other one
    swapped = [SceneObject(o.name, p.mesh, p.pose) for o, p in zip(objects, objects[::-1])]
    assert all(r.iou_2d == 0.0 for r in evaluate_correspondence(swapped, objects, cam))
    with pytest.raises(ValueError, match="ccm_ids must give 2 distinct ids"):
        evaluate_correspondence(objects, objects, cam, ccm, valid, ccm_ids=[1, 1])


def test_correspondence_of_a_missing_object(own_scene):
    objects, cam, _ = own_scene
    ccm, valid = _ccm(objects, cam)
    full = evaluate_correspondence(objects, objects, cam, ccm, valid)
    res = evaluate_correspondence(objects[1:], objects, cam, ccm, valid)
    lost, kept = res
    assert (lost.index, lost.placed, lost.iou_2d) == (0, False, 0.0)
    assert np.isnan(lost.mesh_gt.chamfer) and lost.mesh_gt.f_scores == (0.0, 0.0)
    assert lost.ccm_gt is None and lost.ccm_mesh is None  # a CCM without a pose places nothing
    # the two objects do not overlap in the image: the placed one scores as before
    assert (kept.index, kept.placed) == (1, True)
    assert (kept.iou_2d, kept.mesh_gt, kept.ccm_gt) == (
        full[1].iou_2d,
        full[1].mesh_gt,
        full[1].ccm_gt,
    )
