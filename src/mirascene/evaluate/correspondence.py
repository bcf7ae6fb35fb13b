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
from pathlib import Path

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

__all__ = [
    "SETTINGS",
    "CaseCorrespondence",
    "CorrespondenceResult",
    "CorrespondenceSummary",
    "ReconstructionCCMs",
    "correspond_case",
    "evaluate_correspondence",
    "read_reconstruction_ccms",
    "summarize_correspondence",
]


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


@dataclass(frozen=True, eq=False)
class ReconstructionCCMs:
    """The full-image CCMs of a reconstruction folder (:func:`read_reconstruction_ccms`)."""

    ccm: np.ndarray
    """``(K, H, W, 3)`` canonical coordinates (``OUT/ccm/NNN.npy``)."""
    valid: np.ndarray
    """``(K, H, W)`` bool: a finite, non-zero CCM value at a pixel with depth (``pcm.npy`` not
    0); the pipeline writes 0 where an object has no CCM."""
    ids: tuple[int, ...]
    """The object id of each row (the file numbers ``NNN``)."""


def read_reconstruction_ccms(folder: str | Path) -> ReconstructionCCMs:
    """``FOLDER/ccm/NNN.npy`` and ``FOLDER/pcm.npy`` of a ``mira-scene reconstruct`` folder.

    Raises:
        ValueError: naming the file, when ``pcm.npy`` is missing or unreadable, a CCM file is
            unreadable, or a shape is not ``(H, W, 3)`` like the point map.
    """
    folder = Path(folder)
    pcm = _read_array(folder / "pcm.npy", None)
    depth = np.isfinite(pcm).all(-1) & (pcm != 0).any(-1)
    files = sorted((folder / "ccm").glob("[0-9][0-9][0-9]*.npy"))
    ids = tuple(int(f.stem) for f in files if f.stem.isdigit())
    rows = [_read_array(folder / "ccm" / f"{i:03d}.npy", pcm.shape) for i in ids]
    ccm = np.stack(rows) if rows else np.zeros((0, *pcm.shape), np.float32)
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(ccm).all(-1) & (ccm != 0).any(-1) & depth
    return ReconstructionCCMs(np.nan_to_num(ccm), valid, ids)


def _read_array(path: Path, shape) -> np.ndarray:
    try:
        a = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: unreadable ({err})") from None
    if a.ndim != 3 or a.shape[2] != 3 or (shape is not None and a.shape != tuple(shape)):
        want = "(H, W, 3)" if shape is None else str(tuple(shape))
        raise ValueError(f"{path}: shape {a.shape}, expected {want}")
    return np.asarray(a, np.float64)


@dataclass(frozen=True)
class CaseCorrespondence:
    """The 3D-2D correspondence of one case's objects, or the error that stopped it."""

    name: str
    objects: tuple[CorrespondenceResult, ...] = ()
    error: str | None = None


def correspond_case(
    case_dir: str | Path, pred_dir: str | Path, thresholds: tuple[float, ...] = (0.01, 0.05)
) -> CaseCorrespondence:
    """:func:`evaluate_correspondence` of the reconstruction folder ``pred_dir`` (``scene.glb``
    and ``poses.json``: the placed objects; ``ccm/NNN.npy`` and ``pcm.npy``: the CCMs, see
    :func:`read_reconstruction_ccms`) against the case folder ``case_dir`` (its GT meshes and
    poses, rendered through its camera). An unreadable input, or a folder whose files are not
    one run's (:func:`mirascene.formats.manifest.check_folder`), becomes the ``error``."""
    from mirascene.evaluate.pairing import read_prediction
    from mirascene.formats.cases import read_case
    from mirascene.formats.manifest import check_folder

    case_dir, pred_dir = Path(case_dir), Path(pred_dir)
    try:
        check_folder(pred_dir)
        case = read_case(case_dir, strict_gt=False)
        if case.objects is None or case.camera is None:
            raise ValueError(f"{case_dir / 'gt'}: no ground truth (scene_camera.glb, camera.json)")
        pred = read_prediction(pred_dir / "scene.glb", case.objects)
        ccms = read_reconstruction_ccms(pred_dir)
        if ccms.ccm.shape[1:3] != (case.height, case.width):
            raise ValueError(f"{pred_dir / 'pcm.npy'}: not of the case's image size")
        results = evaluate_correspondence(
            pred.objects, case.objects, case.camera, ccms.ccm, ccms.valid, thresholds, ccms.ids
        )
        return CaseCorrespondence(case_dir.name, results)
    except ValueError as err:
        return CaseCorrespondence(case_dir.name, error=str(err))


SETTINGS = ("mesh_gt", "ccm_gt", "ccm_mesh")
"""The paper's three settings (Table 3): Mesh+GT, CCM+GT, CCM+Mesh."""


@dataclass(frozen=True)
class CorrespondenceSummary:
    """Object-equal means of one setting over a set of cases (:func:`summarize_correspondence`)."""

    setting: str
    """One of :data:`SETTINGS`."""
    objects: int
    """Objects scored. Mesh+GT: every GT object (one the prediction lacks at F-scores and
    2D-IoU 0); CCM+GT and CCM+Mesh: the placed objects with at least one valid CCM pixel (a
    baseline has none)."""
    cd: float
    """Mean L1 Chamfer distance over the scored objects that have points (NaN if none)."""
    f_scores: tuple[float, ...]
    """Mean F-score at each threshold over the scored objects."""
    iou_2d: float
    """Mesh+GT only: mean 2D IoU of the visible masks (NaN for the CCM settings)."""


def summarize_correspondence(
    cases: Sequence[CaseCorrespondence], thresholds: tuple[float, ...] = (0.01, 0.05)
) -> tuple[CorrespondenceSummary, ...]:
    """One :class:`CorrespondenceSummary` per setting over the objects of the cases without
    error."""
    objects = [o for c in cases if c.error is None for o in c.objects]
    out = []
    for setting in SETTINGS:
        if setting == "mesh_gt":
            scored = [(o.mesh_gt, o.iou_2d) for o in objects]
        else:
            scored = [
                (getattr(o, setting), np.nan)
                for o in objects
                if getattr(o, setting) is not None and getattr(o, setting).points > 0
            ]
        cds = np.array([s.chamfer for s, _ in scored], dtype=np.float64)
        cds = cds[np.isfinite(cds)]
        fs = tuple(
            float(np.mean([s.f_at(t) for s, _ in scored])) if scored else float("nan")
            for t in thresholds
        )
        iou = float(np.mean([i for _, i in scored])) if scored else float("nan")
        cd = float(cds.mean()) if len(cds) else float("nan")
        out.append(CorrespondenceSummary(setting, len(scored), cd, fs, iou))
    return tuple(out)
