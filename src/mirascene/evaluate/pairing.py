"""Which predicted object is which ground-truth object: pairing by object id.

An object's id is the number of its node name (``object_007`` and the release's ``geometry_7``
both have id 7) or, for an object without such a name, its position in its list. A predicted
scene may lack objects (a failed fit is left out of ``scene.glb`` and marked in ``poses.json``):
:func:`pair_objects` returns, for every ground-truth object in order, its prediction or
``None``, so that the protocol can score the missing ones at their worst-case values instead
of dropping the scene. :func:`read_prediction` does this for a reconstruction folder.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "Prediction",
    "object_id",
    "object_ids",
    "pair_objects",
    "posed_vertices",
    "read_prediction",
]

_ID = re.compile(r"^(?:object|geometry)_(\d+)$")
PLACED = "ok"
"""Status of an object that the prediction placed (``poses.json``'s status of a good fit)."""
MISSING = "missing"
"""Status of a ground-truth object with neither a node in ``scene.glb`` nor a status."""


def object_id(name: str | None) -> int | None:
    """The id of a node name ``object_<digits>`` or ``geometry_<digits>``; None otherwise."""
    match = _ID.match(name or "")
    return int(match.group(1)) if match else None


def object_ids(objects: Sequence, what: str = "objects") -> list[int | None]:
    """Ids of ``objects`` (by ``.name``, else the position in the list; None for a None
    entry); raises ValueError on a repeated id."""
    ids = []
    for k, o in enumerate(objects):
        i = None if o is None else object_id(getattr(o, "name", None))
        ids.append(None if o is None else k if i is None else i)
    repeated = sorted({i for i in ids if i is not None and ids.count(i) > 1})
    if repeated:
        raise ValueError(f"{what}: repeated object ids {repeated}")
    return ids


def pair_objects(pred: Sequence, gt: Sequence) -> list:
    """``pred`` reordered onto ``gt`` by object id: entry ``k`` is the prediction of ``gt[k]``
    or None when the prediction lacks it (``len == len(gt)``). ``pred`` may list the placed
    objects alone, in any order, or hold None entries (skipped; an unnamed object's id is
    still its position).

    Raises:
        ValueError: on a repeated id, or a predicted id that no ground-truth object has.
    """
    gt_ids = object_ids(gt, "ground truth")
    by_id = {i: o for i, o in zip(object_ids(pred, "prediction"), pred) if o is not None}
    extra = sorted(set(by_id) - set(gt_ids))
    if extra:
        raise ValueError(f"predicted object ids {extra} are not in the ground truth {gt_ids}")
    return [by_id.get(i) for i in gt_ids]


@dataclass(frozen=True)
class Prediction:
    """A predicted scene paired with its ground truth."""

    objects: tuple
    """One entry per ground-truth object, in its order: the placed prediction or None."""
    status: tuple[str, ...]
    """Per ground-truth object: ``ok`` where placed, else ``poses.json``'s status (e.g.
    ``failed``, ``insufficient``, ``degenerate``) or ``missing``."""

    @property
    def placed(self) -> int:
        return sum(o is not None for o in self.objects)


def read_prediction(scene_glb: str | Path, gt: Sequence, poses: str | Path | None = None):
    """The prediction of a reconstruction folder paired with ``gt`` (:class:`Prediction`).

    ``scene_glb`` holds the placed objects (nodes ``object_NNN`` or ``geometry_N``);
    ``poses`` (default: ``poses.json`` beside it, if there) maps node names to entries with a
    ``status``. An object is placed when it has a node and no status other than ``ok``: a node
    whose status is not ``ok`` counts as failed, and so does an object without a node (status
    ``missing`` unless ``poses.json`` gives a failure). A folder with ``poses.json`` but no
    ``scene.glb`` (``mira-scene reconstruct`` writes none when every object failed) is scored
    with nothing placed.

    Raises:
        ValueError: naming the file, when there is neither ``scene_glb`` nor ``poses``, for an
            unreadable file, a ``poses.json`` that is not a JSON object of entries, and the
            errors of :func:`pair_objects` (ids of ``poses.json`` included).
    """
    from mirascene.formats.glb import read_scene_glb

    scene_glb = Path(scene_glb)
    poses = scene_glb.parent / "poses.json" if poses is None else Path(poses)
    status = _read_status(poses) if poses.is_file() else None
    if not scene_glb.is_file() and status is None:
        raise ValueError(f"{scene_glb}: missing prediction")
    placed = read_scene_glb(scene_glb, strict=False) if scene_glb.is_file() else []
    pairs = pair_objects(placed, gt)
    gt_ids = object_ids(gt, "ground truth")
    by_id = {object_id(name): s for name, s in (status or {}).items()}
    unknown = sorted(set(by_id) - set(gt_ids), key=str)
    if unknown:
        raise ValueError(f"{poses}: object ids {unknown} are not in the ground truth {gt_ids}")
    out, states = [], []
    for i, obj in zip(gt_ids, pairs):
        s = by_id.get(i, PLACED)
        if obj is None and s == PLACED:
            s = MISSING
        out.append(obj if s == PLACED else None)
        states.append(s)
    return Prediction(tuple(out), tuple(states))


def _read_status(path: Path) -> dict[str, str]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: unreadable ({err})") from err
    if not isinstance(doc, Mapping) or not all(isinstance(v, Mapping) for v in doc.values()):
        raise ValueError(f"{path}: expected a JSON object of per-object entries")
    return {str(k): str(v.get("status", PLACED)) for k, v in doc.items()}


def posed_vertices(obj) -> np.ndarray:
    """Camera-frame vertices ``(V', 3)`` that faces use: their box and diameter are the
    surface's."""
    v = np.asarray(obj.mesh.vertices, dtype=np.float64)
    used = np.unique(np.asarray(obj.mesh.faces).reshape(-1)) if len(obj.mesh.faces) else None
    return obj.pose.apply(v if used is None else v[used])
