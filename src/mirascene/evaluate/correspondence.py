"""3D-2D correspondence quality (the paper's Table 3, CUPID's protocol), objects paired by id.

For every ground-truth object, three pairs of visible-surface point sets are compared with
:func:`~mirascene.evaluate.metrics.correspondence_score`: *Mesh+GT* (the rendered posed
prediction's depth against the GT render's), *CCM+GT* (the CCM-induced points ``s R C(u) + t``
against the GT render's depth) and *CCM+Mesh* (CCM-induced points against the prediction's own
depth). Predictions and CCM rows are matched to the GT objects by object id
(:mod:`mirascene.evaluate.pairing`), never by list position.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mirascene.assets.types import PosedObject
from mirascene.evaluate.metrics import (
    CorrespondenceScore,
    bounding_box,
    correspondence_score,
    mask_iou,
)
from mirascene.evaluate.pairing import object_ids, pair_objects, posed_vertices
from mirascene.geometry.types import PinholeCamera

__all__ = ["CorrespondenceResult", "evaluate_correspondence"]


@dataclass(frozen=True)
class CorrespondenceResult:
    """3D-2D correspondence quality of one ground-truth object."""

    index: int
    """The object's id (``object_NNN`` -> ``NNN``; its position when it has no such name)."""
    iou_2d: float
    """IoU of the object's visible masks in the predicted and the GT renders (0: not placed)."""
    mesh_gt: CorrespondenceScore
    """Depth points of the rendered posed prediction against those of the GT render (no points,
    i.e. CD NaN and F-scores 0, when the prediction lacks the object)."""
    ccm_gt: CorrespondenceScore | None
    """CCM-induced points ``s R C(u) + t`` against the GT render's depth points (None: no CCM
    row for the object, or no predicted pose to place it)."""
    ccm_mesh: CorrespondenceScore | None
    """CCM-induced points against the predicted mesh's depth points (internal consistency)."""
    placed: bool = True
    """Whether the prediction has the object."""


def evaluate_correspondence(
    pred: Sequence,
    gt: Sequence,
    camera: PinholeCamera,
    ccm: np.ndarray | None = None,
    ccm_valid: np.ndarray | None = None,
    thresholds: tuple[float, ...] = (0.01, 0.05),
    ccm_ids: Sequence[int] | None = None,
) -> tuple[CorrespondenceResult, ...]:
    """The Mesh+GT, CCM+GT and CCM+Mesh settings for each ground-truth object, in ``gt``'s order.

    Args:
        pred: the placed predicted objects (``.name``, ``.mesh``, ``.pose``), any order, any
            subset of the GT's ids; paired with ``gt`` by :func:`pair_objects`.
        gt: the ground-truth objects.
        camera: both scenes are rendered from it; an object's point set is the back-projected
            depth of the pixels where it is visible.
        ccm, ccm_valid: full-image CCMs ``(K, H, W, 3)`` on ``(K, H, W)`` (``OUT/ccm/NNN.npy``),
            posed by the paired prediction's Sim(3).
        thresholds: F-score thresholds.
        ccm_ids: the object id of each CCM row (default ``0 .. K-1``, the file numbers).

    All points are expressed relative to the GT object's box, ``x' = (x - centre) / longest
    side``, before :func:`correspondence_score`.

    Raises:
        ValueError: for the pairing errors of :func:`pair_objects`, or ``ccm_ids`` whose length
            is not ``K`` or that repeat an id.
    """
    from mirascene.render import render

    paired = pair_objects(pred, gt)
    placed = [o for o in paired if o is not None]
    slot = {id(o): j for j, o in enumerate(placed)}  # instance number in the predicted render
    rows = {}
    if ccm is not None and ccm_valid is not None:
        ids = list(range(len(ccm))) if ccm_ids is None else [int(i) for i in ccm_ids]
        if len(ids) != len(ccm) or len(set(ids)) != len(ids):
            raise ValueError(f"ccm_ids must give {len(ccm)} distinct ids, got {ids}")
        rows = {i: r for r, i in enumerate(ids)}
    rp = render([PosedObject(o.mesh, o.pose) for o in placed], camera, amodal=False)
    rg = render([PosedObject(o.mesh, o.pose) for o in gt], camera, amodal=False)
    out = []
    for k, (i, obj) in enumerate(zip(object_ids(gt, "ground truth"), paired)):
        box = bounding_box(posed_vertices(gt[k]))
        centre, side = box.mean(0), max(float((box[1] - box[0]).max()), 1e-12)
        mg = rg.instance == k
        gt_pts = (rg.pcm[mg] - centre) / side
        if obj is None:
            empty = correspondence_score(np.zeros((0, 3)), gt_pts, thresholds)
            out.append(CorrespondenceResult(i, 0.0, empty, None, None, placed=False))
            continue
        mp = rp.instance == slot[id(obj)]
        mesh_pts = (rp.pcm[mp] - centre) / side
        ccm_gt = ccm_mesh = None
        if i in rows:
            r = rows[i]
            c = (obj.pose.apply(np.asarray(ccm[r])[np.asarray(ccm_valid[r])]) - centre) / side
            ccm_gt = correspondence_score(c, gt_pts, thresholds)
            ccm_mesh = correspondence_score(c, mesh_pts, thresholds)
        mesh_gt = correspondence_score(mesh_pts, gt_pts, thresholds)
        out.append(CorrespondenceResult(i, float(mask_iou(mp, mg)), mesh_gt, ccm_gt, ccm_mesh))
    return tuple(out)
