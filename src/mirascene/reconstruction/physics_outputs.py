"""What stage ``physics`` adds to the output folder (:mod:`mirascene.reconstruction.outputs`).

- ``scene.glb``: the objects at their adjusted poses, and a node ``floor``
  (:data:`mirascene.formats.glb.FLOOR_NODE`): a square in the floor plane under the scene, its
  vertices in the camera frame, identity node matrix (``--no-floor`` leaves it out);
- ``poses.json``: per object, beside the fit (which stays as it was), ``"physics"``: the
  adjusted ``matrix``, ``scale``, ``rotation``, ``translation``, the support, gap, the changes,
  the reprojection change of the mask pixels, and the scene's ``"floor"``
  (``normal``, ``offset`` of ``n . x + d = 0``, status, inliers, threshold, ...);
- ``report.json``: ``"floor"`` and ``"physics"`` (per object, the same summary).
"""

from __future__ import annotations

import numpy as np

from mirascene.assets.types import PosedObject
from mirascene.geometry.types import Sim3
from mirascene.physics.floor import floor_mesh


def floor_object(rec, placed: list) -> PosedObject | None:
    """The floor square as a :class:`PosedObject` (identity pose, camera-frame vertices) under
    the ``placed`` objects (``ReconstructedObject``), or None without a floor."""
    phys = rec.physics
    if phys is None or not phys.floor.ok or not placed:
        return None
    floor = phys.floor
    centres = np.array([rec.pose(o.index).translation for o in placed])
    centre = centres.mean(axis=0)
    n = np.asarray(floor.normal)
    flat = centres - np.outer(centres @ n, n)
    spread = float(np.linalg.norm(flat - (centre - (centre @ n) * n), axis=1).max())
    sizes = max(rec.pose(o.index).scale for o in placed)
    half = max(1.5 * spread + sizes, 0.5 * floor.scene_size)
    return PosedObject(floor_mesh(floor, centre, half), Sim3.identity())


def physics_entry(rec, index: int) -> dict:
    """``{"physics": ...}`` for object ``index``'s ``poses.json`` entry, or ``{}``."""
    phys = rec.physics
    if phys is None:
        return {}
    return {"physics": phys.adjustments[index].to_dict() | {"floor": phys.floor.to_dict()}}


def physics_report(rec) -> dict:
    """``{"floor", "physics"}`` for ``report.json``, or ``{}`` when the stage did not run."""
    phys = rec.physics
    if phys is None:
        return {}
    rows = []
    for a in phys.adjustments:
        row = {k: v for k, v in a.to_dict().items() if k not in ("rotation", "matrix")}
        rows.append({"index": a.index} | row)
    return {"floor": phys.floor.to_dict(), "physics": rows}


__all__ = ["floor_object", "physics_entry", "physics_report"]
