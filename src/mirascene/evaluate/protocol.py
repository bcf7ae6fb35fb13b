"""The paper's evaluation protocol (Appendix "Evaluation Protocol") on scenes of posed meshes.

Objects are paired by index (``object_NNN`` of the prediction with ``object_NNN`` of the ground
truth); a scene whose object counts differ is an error. For every object ``k`` of the scene
with index ``i``, ``samples`` area-weighted surface points are drawn from the canonical mesh
with ``numpy.random.default_rng([seed, i, k])`` (the same stream for prediction and ground
truth, so that identical meshes give identical samples) and posed by the node's Sim(3).

- **Evaluation frame.** The world frame ``c2w`` of ``gt/camera.json`` (Z-up; column scales
  stripped, so it is rigid), as the release evaluates; the camera frame when there is no
  ``c2w`` or when asked for. The yaw sweep of the robust ICP turns about the frame's up axis.
- **Object geometry** (CD, FS@0.1, EMD). Each object's two point sets are normalised
  independently per axis into ``[-0.95, 0.95]^3`` (the release's normalisation), the prediction
  is aligned to the ground truth by :func:`~mirascene.evaluate.icp.robust_icp`, then
  CD (squared form), FS@``tau`` on all samples and EMD on the first ``emd_samples`` of each.
- **Scene layout, 3D-IoU.** Each scene is normalised by its own bounding box (centre at the
  origin, longest side 1), all predicted objects are merged, one robust ICP from prediction to
  ground truth is applied to every predicted object, then the IoU of each object's
  axis-aligned box (the box of its posed vertices, i.e. of its surface) with its GT box.
  A box's longest side depends on the scene's orientation, so (``renormalize``) the aligned
  prediction is normalised again by its box, now seen in the GT's orientation, and aligned
  once more, for up to 3 rounds: a prediction moved by any global similarity then scores ~1.
- **Scene layout, ADD-S, ICP-Rot, 2D-IoU** on the posed objects with no alignment, as the
  release computes them: ADD-S and ICP-Rot on the samples, the GT diameter being that of the
  GT posed mesh; 2D-IoU of the two silhouettes of each object alone (amodal), rendered from
  the case's calibrated camera (:func:`mirascene.render.render`).

Scene means average the objects' finite values; :func:`summarize` weighs scenes equally.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Literal

import numpy as np

from mirascene.evaluate.icp import RobustIcpConfig, RobustIcpResult, robust_icp
from mirascene.evaluate.metrics import (
    CorrespondenceScore,
    IcpRotation,
    SurfaceSamples,
    aabb_iou,
    add_s,
    bounding_box,
    correspondence_score,
    diameter,
    earth_movers_distance,
    icp_rotation_error,
    mask_iou,
    nearest_distances,
    sample_surface,
)
from mirascene.geometry.transforms import project_to_rotation
from mirascene.types import PinholeCamera, PosedObject

__all__ = [
    "HIGHER_IS_BETTER",
    "METRICS",
    "CorrespondenceResult",
    "EvaluationConfig",
    "EvaluationFrame",
    "ObjectResult",
    "SceneResult",
    "Summary",
    "evaluate_case",
    "evaluate_correspondence",
    "evaluate_scene",
    "evaluation_frame",
    "summarize",
]

METRICS = ("cd", "fscore", "emd", "iou_3d", "icp_rot", "iou_2d", "add_s")
"""Per-object metrics in the paper's column order (Table 1)."""
HIGHER_IS_BETTER = frozenset({"fscore", "iou_3d", "iou_2d"})
"""The others (CD, EMD, ICP-Rot, ADD-S) are better when lower."""
_BOX_TOL = 1e-3
"""Re-normalisation stops when the aligned prediction's box moves by less (unit box side)."""


@dataclass(frozen=True)
class EvaluationConfig:
    """Settings of the protocol; the defaults are the paper's."""

    samples: int = 20480
    """Surface samples per object (prediction and ground truth each)."""
    emd_samples: int = 1024
    """Points per object of the exact EMD (the first ones of the samples)."""
    fscore_threshold: float = 0.1
    """F-score distance threshold in the normalised object space."""
    frame: Literal["world", "camera"] = "world"
    """Evaluation frame; ``world`` falls back to ``camera`` when a case has no ``c2w``."""
    object_alignment: bool = True
    """Robust ICP of each normalised object pair before CD / FS / EMD."""
    layout_alignment: bool = True
    """Scene normalisation and robust ICP before 3D-IoU (False: boxes of the posed objects)."""
    renormalize: int = 3
    """Layout: rounds at most of normalising the aligned predicted scene again (its box now seen
    in the GT's orientation) and aligning once more, until its box moves by < 1e-3 of its size;
    0: the single pass of the paper's text, whose box scale depends on the orientation."""
    silhouettes: bool = True
    """Render silhouettes for 2D-IoU (False: NaN)."""
    seed: int = 0
    icp: RobustIcpConfig = field(default_factory=RobustIcpConfig)

    def __post_init__(self) -> None:
        if not 3 <= self.emd_samples <= self.samples:
            got = f"{self.emd_samples} and {self.samples}"
            raise ValueError(f"need 3 <= emd_samples <= samples, got {got}")
        if not (self.fscore_threshold > 0 and self.renormalize >= 0):
            raise ValueError("fscore_threshold must be > 0 and renormalize >= 0")
        if self.frame not in ("world", "camera"):
            raise ValueError(f"frame must be 'world' or 'camera', got {self.frame!r}")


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


@dataclass(frozen=True)
class ObjectResult:
    """The paper's metrics for one matched object pair."""

    index: int
    name: str
    cd: float
    fscore: float
    emd: float
    iou_3d: float
    icp_rot: float
    """Degrees; NaN when the ICP fit is not valid."""
    iou_2d: float
    add_s: float
    alignment: str = "fine"
    """Stage of the object's robust ICP (``fine``, ``coarse``, ``identity`` or ``none``)."""


@dataclass(frozen=True)
class SceneResult:
    """One scene: its objects' metrics, or the error that stopped it."""

    name: str
    index: int
    objects: tuple[ObjectResult, ...] = ()
    error: str | None = None
    frame: str = ""
    layout: np.ndarray | None = None
    """``(4, 4)`` similarity of the scene-level alignment, from the prediction's evaluation frame
    to the GT's normalised one (None: not run)."""
    seconds: float = 0.0

    def mean(self, metric: str) -> float:
        """Mean of ``metric`` over the objects with a finite value (NaN if none)."""
        values = np.array([getattr(o, metric) for o in self.objects], dtype=np.float64)
        values = values[np.isfinite(values)]
        return float(values.mean()) if len(values) else float("nan")

    def means(self) -> dict[str, float]:
        return {m: self.mean(m) for m in METRICS}

    def to_dict(self) -> dict:
        d = asdict(self)
        d["layout"] = None if self.layout is None else np.asarray(self.layout).tolist()
        return d

    @staticmethod
    def from_dict(d: dict) -> SceneResult:
        nan = lambda v: float("nan") if v is None else v  # strict JSON stores NaN as null
        objects = tuple(
            ObjectResult(**{k: nan(v) for k, v in o.items()}) for o in d.get("objects", ())
        )
        layout = None if d.get("layout") is None else np.asarray(d["layout"], dtype=np.float64)
        keep = {f.name for f in fields(SceneResult)} - {"objects", "layout"}
        return SceneResult(objects=objects, layout=layout, **{k: d[k] for k in keep if k in d})


@dataclass(frozen=True)
class Summary:
    """Scene-equal averages over the scenes that were evaluated."""

    scenes: int
    errors: int
    objects: int
    means: dict[str, float]


def summarize(results: Sequence[SceneResult]) -> Summary:
    """Average each metric over the scenes without error, each scene counting once (its own
    object mean), skipping scenes where it is NaN."""
    ok = [r for r in results if r.error is None]
    means = {}
    for m in METRICS:
        values = np.array([r.mean(m) for r in ok], dtype=np.float64)
        values = values[np.isfinite(values)]
        means[m] = float(values.mean()) if len(values) else float("nan")
    return Summary(len(ok), len(results) - len(ok), sum(len(r.objects) for r in ok), means)


def evaluate_scene(
    pred: Sequence,
    gt: Sequence,
    camera: PinholeCamera | None = None,
    c2w: np.ndarray | None = None,
    *,
    name: str = "scene",
    index: int = 0,
    config: EvaluationConfig = EvaluationConfig(),
    align: Callable[..., RobustIcpResult] = robust_icp,
    rotation_error: Callable[..., IcpRotation] = icp_rotation_error,
) -> SceneResult:
    """All metrics of a predicted scene against its ground truth (module docstring).

    Args:
        pred, gt: objects with ``.mesh`` (canonical ``trimesh.Trimesh``) and ``.pose`` (Sim3,
            canonical to camera), e.g. :class:`mirascene.export.SceneObject`; paired by index.
        camera: the calibrated input camera for 2D-IoU (None: 2D-IoU is NaN).
        c2w: ``(4, 4)`` camera-to-world of the ground truth (None: camera frame).
        name, index: the scene's name and its index among all scenes (seeds the samples).
        config: :class:`EvaluationConfig`.
        align, rotation_error: the alignment primitives, called as
            ``align(source, target, up, target_normals, config.icp)`` and
            ``rotation_error(pred, gt, gt_diameter)`` (the benchmark swaps in Open3D's ICP).

    Raises:
        ValueError: when the object counts differ or the scene is empty.
    """
    t0 = time.perf_counter()
    if len(pred) != len(gt):
        raise ValueError(f"object count mismatch: {len(pred)} predicted, {len(gt)} ground truth")
    if len(gt) == 0:
        raise ValueError("the ground-truth scene has no objects")
    cfg, frame = config, evaluation_frame(c2w, config.frame)
    seeds = [[cfg.seed, index, k] for k in range(len(gt))]
    ps = [_posed_samples(o, cfg.samples, s) for o, s in zip(pred, seeds)]
    gs = [_posed_samples(o, cfg.samples, s) for o, s in zip(gt, seeds)]
    pv = [_posed_vertices(o) for o in pred]
    gv = [_posed_vertices(o) for o in gt]

    geometry = [_object_geometry(p, g, frame, cfg, align) for p, g in zip(ps, gs)]
    iou_3d, layout = _layout_iou(ps, gs, pv, gv, frame, cfg, align)
    iou_2d = np.full(len(gt), np.nan)
    if camera is not None and cfg.silhouettes:
        iou_2d = mask_iou(_silhouettes(pred, camera), _silhouettes(gt, camera))
    objects = []
    for k, (p, g) in enumerate(zip(ps, gs)):
        d = float(diameter(gv[k]))
        rot = rotation_error(p.points, g.points, d)
        cd, fs, emd, stage = geometry[k]
        objects.append(
            ObjectResult(
                index=k,
                name=str(getattr(gt[k], "name", f"object_{k:03d}")),
                cd=cd,
                fscore=fs,
                emd=emd,
                iou_3d=float(iou_3d[k]),
                icp_rot=rot.degrees,
                iou_2d=float(iou_2d[k]),
                add_s=float(add_s(p.points, g.points, d)),
                alignment=stage,
            )
        )
    seconds = time.perf_counter() - t0
    return SceneResult(name, index, tuple(objects), None, frame.name, layout, seconds)


def evaluate_case(
    case_dir: str | Path,
    pred_scene: str | Path,
    *,
    index: int = 0,
    config: EvaluationConfig = EvaluationConfig(),
) -> SceneResult:
    """:func:`evaluate_scene` of ``pred_scene`` (a ``scene.glb``) against the case folder
    ``case_dir`` (``gt/scene_camera.glb``, ``gt/camera.json``, its camera); any unreadable
    file or mismatch becomes the result's ``error`` instead of an exception."""
    from mirascene.data.cases import read_case
    from mirascene.export import read_scene_glb

    case_dir, pred_scene = Path(case_dir), Path(pred_scene)
    try:
        case = read_case(case_dir, strict_gt=False)
        if case.objects is None:
            raise ValueError(f"{case_dir / 'gt' / 'scene_camera.glb'}: missing")
        if not pred_scene.is_file():
            raise ValueError(f"{pred_scene}: missing prediction")
        pred = read_scene_glb(pred_scene, strict=False)
        return evaluate_scene(
            pred,
            case.objects,
            case.camera,
            case.c2w,
            name=case_dir.name,
            index=index,
            config=config,
        )
    except ValueError as err:  # includes numpy's LinAlgError
        return SceneResult(case_dir.name, index, error=str(err))


@dataclass(frozen=True)
class CorrespondenceResult:
    """3D-2D correspondence quality of one object (the paper's Table 3, CUPID's protocol)."""

    index: int
    iou_2d: float
    """IoU of the object's visible masks in the predicted and the GT renders."""
    mesh_gt: CorrespondenceScore
    """Depth points of the rendered posed prediction against those of the GT render."""
    ccm_gt: CorrespondenceScore | None
    """CCM-induced points ``s R C(u) + t`` against the GT render's depth points."""
    ccm_mesh: CorrespondenceScore | None
    """CCM-induced points against the predicted mesh's depth points (internal consistency)."""


def evaluate_correspondence(
    pred: Sequence,
    gt: Sequence,
    camera: PinholeCamera,
    ccm: np.ndarray | None = None,
    ccm_valid: np.ndarray | None = None,
    thresholds: tuple[float, ...] = (0.01, 0.05),
) -> tuple[CorrespondenceResult, ...]:
    """The Mesh+GT, CCM+GT and CCM+Mesh settings for each object ``k``.

    Both scenes are rendered from ``camera``; object ``k``'s point sets are the back-projected
    depth of the pixels where it is visible (``instance == k``) and, with a full-image CCM
    ``ccm (K, H, W, 3)`` on ``ccm_valid (K, H, W)``, the CCM-induced points posed by the
    predicted Sim(3). All are expressed relative to the GT object's box,
    ``x' = (x - centre) / longest side``, before :func:`correspondence_score`.
    """
    from mirascene.render import render

    if len(pred) != len(gt):
        raise ValueError(f"object count mismatch: {len(pred)} predicted, {len(gt)} ground truth")
    rp = render([PosedObject(o.mesh, o.pose) for o in pred], camera, amodal=False)
    rg = render([PosedObject(o.mesh, o.pose) for o in gt], camera, amodal=False)
    pcm_p, pcm_g = rp.pcm, rg.pcm
    out = []
    for k in range(len(gt)):
        box = bounding_box(_posed_vertices(gt[k]))
        centre, side = box.mean(0), max(float((box[1] - box[0]).max()), 1e-12)
        mp, mg = rp.instance == k, rg.instance == k
        mesh_pts, gt_pts = (pcm_p[mp] - centre) / side, (pcm_g[mg] - centre) / side
        ccm_gt = ccm_mesh = None
        if ccm is not None and ccm_valid is not None:
            c = (pred[k].pose.apply(np.asarray(ccm[k])[np.asarray(ccm_valid[k])]) - centre) / side
            ccm_gt = correspondence_score(c, gt_pts, thresholds)
            ccm_mesh = correspondence_score(c, mesh_pts, thresholds)
        mesh_gt = correspondence_score(mesh_pts, gt_pts, thresholds)
        out.append(CorrespondenceResult(k, float(mask_iou(mp, mg)), mesh_gt, ccm_gt, ccm_mesh))
    return tuple(out)


def _posed_samples(obj, count: int, seed: list[int]) -> SurfaceSamples:
    s = sample_surface(obj.mesh.vertices, obj.mesh.faces, count, np.random.default_rng(seed))
    return SurfaceSamples(obj.pose.apply(s.points), s.normals @ obj.pose.rotation.T)


def _posed_vertices(obj) -> np.ndarray:
    """Camera-frame vertices that faces use: their box and diameter are the surface's."""
    v = np.asarray(obj.mesh.vertices, dtype=np.float64)
    used = np.unique(np.asarray(obj.mesh.faces).reshape(-1)) if len(obj.mesh.faces) else None
    return obj.pose.apply(v if used is None else v[used])


def _per_axis(points: np.ndarray, normals: np.ndarray | None = None):
    """Each axis into ``[-0.95, 0.95]`` (a flat axis only shifted); normals follow the
    inverse-transpose scaling."""
    lo, hi = points.min(0), points.max(0)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    out = 1.9 * (points - lo) / span - 0.95
    if normals is None:
        return out, None
    n = normals * (span / 1.9)
    return out, n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


def _object_geometry(p: SurfaceSamples, g: SurfaceSamples, frame: EvaluationFrame, cfg, align):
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


def _layout_iou(ps, gs, pv, gv, frame: EvaluationFrame, cfg, align):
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


def _silhouettes(objects: Sequence, camera: PinholeCamera) -> np.ndarray:
    """``(K, H, W)`` amodal silhouettes: each object's pixels when rendered alone."""
    from mirascene.render import render

    return render([PosedObject(o.mesh, o.pose) for o in objects], camera, amodal=True).amodal
