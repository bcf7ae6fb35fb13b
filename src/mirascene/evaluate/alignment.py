"""The evaluation frame, the normalisations and the alignments that precede the metrics of
:mod:`mirascene.evaluate.protocol` (see its docstring for the protocol they implement).

- :func:`evaluation_frame`: camera frame -> world frame (Z-up) of ``gt/camera.json``'s ``c2w``.
- :func:`object_geometry`: per-axis normalisation of an object pair into ``[-0.95, 0.95]^3``,
  robust ICP, then CD, FS and EMD.
- :func:`layout_iou`: scene-box normalisation, one robust ICP of the merged prediction, the
  re-normalisation rounds, then the box IoU of every object.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from mirascene.assets.types import PosedObject
from mirascene.evaluate.metrics import (
    SurfaceSamples,
    aabb_iou,
    bounding_box,
    earth_movers_distance,
    nearest_distances,
    sample_surface,
)
from mirascene.evaluate.robust_icp import RobustIcpConfig
from mirascene.geometry.points import column_extent
from mirascene.geometry.transforms import project_to_rotation
from mirascene.geometry.types import PinholeCamera

__all__ = [
    "EvaluationFrame",
    "evaluation_frame",
    "layout_iou",
    "object_geometry",
    "posed_samples",
    "silhouettes",
]

_BOX_TOL = 1e-3
"""Re-normalisation stops when the aligned prediction's box moves by less (unit box side)."""


@dataclass(frozen=True)
class EvaluationFrame:
    """A rigid map ``x -> R x + t`` from the camera frame to the evaluation frame."""

    rotation: np.ndarray
    translation: np.ndarray
    up: np.ndarray
    """``(3,)`` up axis in the evaluation frame (the yaw-sweep axis)."""
    name: str
    """``world`` or ``camera``."""

    def apply(self, points: np.ndarray) -> np.ndarray:
        return points @ self.rotation.T + self.translation


def evaluation_frame(c2w: np.ndarray | None, frame: str = "world") -> EvaluationFrame:
    """The evaluation frame of a case: ``world`` (rigid part of ``c2w (4, 4)``, up +Z) when
    ``c2w`` is given and asked for; else the camera frame with up ``R_c2w^T e_z`` (world up
    seen from the camera), or OpenGL's +Y when there is no ``c2w``."""
    if c2w is None:
        return EvaluationFrame(np.eye(3), np.zeros(3), np.array([0.0, 1.0, 0.0]), "camera")
    c2w = np.asarray(c2w, dtype=np.float64)
    rot = project_to_rotation(c2w[:3, :3] / np.linalg.norm(c2w[:3, :3], axis=0))
    if frame == "world":
        return EvaluationFrame(rot, c2w[:3, 3].copy(), np.array([0.0, 0.0, 1.0]), "world")
    return EvaluationFrame(np.eye(3), np.zeros(3), rot.T @ np.array([0.0, 0.0, 1.0]), "camera")


def posed_samples(obj, count: int, seed: list[int]) -> SurfaceSamples:
    """``count`` surface samples of ``obj.mesh`` drawn with ``default_rng(seed)``, posed by
    ``obj.pose`` (points and face normals, camera frame)."""
    s = sample_surface(obj.mesh.vertices, obj.mesh.faces, count, np.random.default_rng(seed))
    return SurfaceSamples(obj.pose.apply(s.points), s.normals @ obj.pose.rotation.T)


def _per_axis(points: np.ndarray, normals: np.ndarray | None = None):
    """Each axis into ``[-0.95, 0.95]`` (a flat axis only shifted); normals follow the
    inverse-transpose scaling."""
    lo, hi = column_extent(points)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    out = 1.9 * (points - lo) / span - 0.95
    if normals is None:
        return out, None
    n = normals * (span / 1.9)
    return out, n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def object_geometry(p: SurfaceSamples, g: SurfaceSamples, frame: EvaluationFrame, cfg, align):
    """``(cd, fscore, emd, stage)`` of one object pair: both normalised per axis, the
    prediction aligned by ``align`` (when ``cfg.object_alignment``), then CD (squared), FS at
    ``cfg.fscore_threshold`` and EMD on the first ``cfg.emd_samples`` points."""
    pn, _ = _per_axis(frame.apply(p.points))
    gn, normals = _per_axis(frame.apply(g.points), g.normals @ frame.rotation.T)
    stage = "none"
    if cfg.object_alignment:
        res = align(pn, gn, frame.up, normals, cfg.icp)
        pn, stage = res.transform.apply(pn), res.stage
    nd = nearest_distances(pn, gn)
    m = cfg.emd_samples
    emd = float(earth_movers_distance(pn[:m], gn[:m]))
    return float(nd.chamfer()), float(nd.f_score(cfg.fscore_threshold)), emd, stage


def layout_iou(ps, gs, pv, gv, frame: EvaluationFrame, cfg, align):
    """3D-IoU per object after the scene-level alignment (module docstring), and the ``(4, 4)``
    similarity from the prediction's evaluation frame to the GT's normalised frame."""
    pv = [frame.apply(v) for v in pv]
    gv = [frame.apply(v) for v in gv]
    if not cfg.layout_alignment:
        boxes = [np.stack([bounding_box(v) for v in vs]) for vs in (pv, gv)]
        return aabb_iou(*boxes), None
    src = np.concatenate([frame.apply(s.points) for s in ps])
    norm_g = _box_normaliser(gv)
    dst = _apply(norm_g, np.concatenate([frame.apply(s.points) for s in gs]))
    normals = np.concatenate([s.normals for s in gs]) @ frame.rotation.T
    m = np.eye(4)
    icp = replace(cfg.icp, fine_points=cfg.icp.fine_points or cfg.samples)  # one object's worth
    for again in range(1 + cfg.renormalize):
        n = _box_normaliser([_apply(m, v) for v in pv])  # after the first: GT orientation
        if again and max(abs(n[0, 0] - 1), np.abs(n[:3, 3]).max()) < _BOX_TOL:
            break
        res = align(_apply(n @ m, src), dst, frame.up, normals, _refine(icp) if again else icp)
        m = res.transform.matrix @ n @ m
    box_p = np.stack([bounding_box(_apply(m, v)) for v in pv])
    box_g = np.stack([bounding_box(_apply(norm_g, v)) for v in gv])
    return aabb_iou(box_p, box_g), m


def _refine(icp: RobustIcpConfig) -> RobustIcpConfig:
    """A re-normalisation round starts aligned: no yaw sweep, one seed."""
    return replace(icp, yaw_candidates=1, top_k=1)


def _box_normaliser(vertices: list[np.ndarray]) -> np.ndarray:
    """``(4, 4)`` map putting the joint box's centre at 0 and its longest side at 1."""
    box = bounding_box(np.concatenate(vertices))
    side = max(float((box[1] - box[0]).max()), 1e-12)
    m = np.eye(4) / side
    m[:3, 3], m[3, 3] = -box.mean(0) / side, 1.0
    return m


def _apply(m: np.ndarray, x: np.ndarray) -> np.ndarray:
    return x @ m[:3, :3].T + m[:3, 3]


def silhouettes(objects: Sequence, camera: PinholeCamera) -> np.ndarray:
    """``(K, H, W)`` amodal silhouettes: each object's pixels when rendered alone."""
    from mirascene.render import render

    return render([PosedObject(o.mesh, o.pose) for o in objects], camera, amodal=True).amodal
