"""Which predicted object is which ground-truth object when ids do not say: matching by masks.

Masks that a segmenter made (``mira-scene reconstruct --masks auto|sam``) are numbered in its
own order, so predicted object ``k`` need not be ground-truth object ``k``, and there may be
more or fewer of them. The predicted masks (``PRED/masks/NNN.png``) are matched to the
ground-truth visible masks (``CASE/input/mask_NNN.png``) one-to-one by the Hungarian assignment
(:func:`scipy.optimize.linear_sum_assignment`) maximising the summed 2D mask IoU; a pair counts
as a match only when its IoU is at least :data:`MATCH_IOU` (0.5: then no mask can match two
others, as in the COCO / PQ convention). A ground-truth object without a match is scored as
failed (status :data:`UNMATCHED`, the worst-case values); a prediction without a match is a
false positive, reported and not scored.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mirascene.evaluate.pairing import Prediction, read_prediction

MATCH_IOU = 0.5
"""Least 2D mask IoU of a predicted and a ground-truth mask for them to be one object."""
UNMATCHED = "unmatched"
"""Status of a ground-truth object that no predicted mask matches."""
SEGMENTED = ("geometric", "sam")
"""``PRED/masks/masks.json`` methods whose masks do not correspond to the ground truth by id."""


@dataclass(frozen=True)
class MaskMatching:
    """A one-to-one matching of predicted masks to ground-truth masks."""

    gt_to_pred: tuple[int | None, ...]
    """Per ground-truth object, the index of its predicted mask, or None (unmatched)."""
    iou: np.ndarray
    """``(P, G)`` mask IoU of every predicted mask with every ground-truth mask."""
    threshold: float
    """Least IoU of a match."""

    @property
    def false_positives(self) -> tuple[int, ...]:
        """Predicted masks matched to no ground-truth object."""
        used = {p for p in self.gt_to_pred if p is not None}
        return tuple(p for p in range(self.iou.shape[0]) if p not in used)

    @property
    def matched_iou(self) -> tuple[float, ...]:
        """The IoU of each matched pair, in ground-truth order."""
        return tuple(float(self.iou[p, g]) for g, p in enumerate(self.gt_to_pred) if p is not None)

    def to_dict(self) -> dict:
        return {
            "threshold": self.threshold,
            "gt_to_pred": list(self.gt_to_pred),
            "matched_iou": [round(v, 6) for v in self.matched_iou],
            "false_positives": list(self.false_positives),
        }


def mask_iou_matrix(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``(P, G)`` IoU ``|A & B| / |A | B|`` of ``(P, H, W)`` and ``(G, H, W)`` bool masks (0
    where both are empty)."""
    pred, gt = np.asarray(pred, bool), np.asarray(gt, bool)
    a = pred.reshape(len(pred), int(np.prod(pred.shape[1:]))).astype(np.float64)
    b = gt.reshape(len(gt), int(np.prod(gt.shape[1:]))).astype(np.float64)
    inter = a @ b.T
    union = a.sum(1)[:, None] + b.sum(1)[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1), 0.0)


def match_masks(pred: np.ndarray, gt: np.ndarray, threshold: float = MATCH_IOU) -> MaskMatching:
    """The Hungarian matching of ``pred (P, H, W)`` to ``gt (G, H, W)`` masks maximising the
    summed IoU, pairs below ``threshold`` dropped (module docstring)."""
    from scipy.optimize import linear_sum_assignment

    pred, gt = np.asarray(pred, bool), np.asarray(gt, bool)
    if pred.ndim != 3 or gt.ndim != 3 or pred.shape[1:] != gt.shape[1:]:
        raise ValueError(f"mask matching: predicted {pred.shape} and ground truth {gt.shape}")
    iou = mask_iou_matrix(pred, gt)
    out: list[int | None] = [None] * len(gt)
    if iou.size:
        rows, cols = linear_sum_assignment(iou, maximize=True)
        for p, g in zip(rows, cols):
            if iou[p, g] >= threshold and iou[p, g] > 0:
                out[g] = int(p)
    return MaskMatching(tuple(out), iou, float(threshold))


def segmentation_method(pred_dir: str | Path) -> str | None:
    """The method ``PRED/masks/masks.json`` records (None: no such file, so the prediction's
    masks were the user's, one per ground-truth object)."""
    path = Path(pred_dir) / "masks" / "masks.json"
    if not path.is_file():
        return None
    try:
        return str(json.loads(path.read_text(encoding="utf-8"))["method"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: unreadable ({err})") from err


def read_matched_prediction(
    scene_glb: str | Path,
    gt: list,
    gt_masks: np.ndarray,
    pred_masks: np.ndarray,
    poses: str | Path | None = None,
    threshold: float = MATCH_IOU,
) -> tuple[Prediction, MaskMatching]:
    """The prediction of a reconstruction folder whose objects are numbered by ``pred_masks``
    (object ``k`` is mask ``k``), paired with ``gt`` through :func:`match_masks` of the masks.

    Entry ``g`` of the :class:`~mirascene.evaluate.pairing.Prediction` is the object of the
    matched mask renamed to ``gt[g]``'s name (so that pairing by id pairs it with ``gt[g]``), or
    None with status :data:`UNMATCHED`; a matched object that failed keeps its
    ``poses.json`` status."""
    matching = match_masks(pred_masks, gt_masks, threshold)
    own = [_Named(f"object_{k:03d}") for k in range(len(pred_masks))]
    mine = read_prediction(scene_glb, own, poses)  # by the prediction's own ids
    objects, status = [], []
    for g, p in enumerate(matching.gt_to_pred):
        name = str(getattr(gt[g], "name", f"object_{g:03d}"))
        obj = None if p is None else mine.objects[p]
        objects.append(None if obj is None else replace(obj, name=name))
        status.append(UNMATCHED if p is None else mine.status[p])
    return Prediction(tuple(objects), tuple(status)), matching


@dataclass(frozen=True)
class _Named:
    name: str


def by_masks(matching: str, pred_dir: str | Path) -> bool:
    """Whether a prediction folder is paired by masks: ``matching`` ``masks``, or ``auto`` with
    a ``masks/masks.json`` whose method is a segmenter's (:data:`SEGMENTED`)."""
    if matching == "masks":
        return True
    return matching == "auto" and segmentation_method(pred_dir) in SEGMENTED


def read_matched_case(scene_glb: str | Path, case, poses=None, threshold: float = MATCH_IOU):
    """:func:`read_matched_prediction` of a reconstruction folder against a case
    (``CaseData``: its ground truth and its visible masks), the predicted masks read from the
    folder's ``masks/`` (``masks.json``, else its ``NNN.png`` files in order)."""
    folder = (Path(scene_glb).parent if poses is None else Path(poses).parent) / "masks"
    pred_masks = read_pred_masks(folder, case.masks.shape[1:])
    gt, gt_masks = case.objects, case.masks
    return read_matched_prediction(scene_glb, gt, gt_masks, pred_masks, poses, threshold)


def read_pred_masks(folder: str | Path, size: tuple[int, int]) -> np.ndarray:
    """``(P, H, W)`` masks of a reconstruction's ``masks/`` folder."""
    from mirascene.formats.images import read_mask
    from mirascene.segment.files import INDEX, mask_name, read_segmentation

    folder = Path(folder)
    if (folder / INDEX).is_file():
        return read_segmentation(folder, size).masks
    paths, k = [], 0
    while (folder / mask_name(k)).is_file():
        paths.append(folder / mask_name(k))
        k += 1
    if not paths:
        raise ValueError(f"{folder}: no predicted masks (masks.json or 000.png ...) to match by")
    return np.stack([read_mask(p, size) for p in paths])


__all__ = [
    "MATCH_IOU",
    "SEGMENTED",
    "UNMATCHED",
    "MaskMatching",
    "by_masks",
    "mask_iou_matrix",
    "match_masks",
    "read_matched_case",
    "read_matched_prediction",
    "read_pred_masks",
    "segmentation_method",
]
