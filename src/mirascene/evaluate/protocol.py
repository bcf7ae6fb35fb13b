"""The paper's evaluation protocol (Appendix "Evaluation Protocol") on scenes of posed meshes.

Objects are paired by id (``object_NNN`` of the prediction with ``object_NNN`` of the ground
truth, :mod:`mirascene.evaluate.pairing`), or, for segmented masks, by a Hungarian matching of
the 2D masks (:mod:`mirascene.evaluate.matching`; unmatched predictions are false positives).
Every ground-truth object is scored: one that the
prediction lacks (failed, missing from ``scene.glb``, or marked failed in ``poses.json``) gets
the worst-case values of :class:`EvaluationConfig` (IoUs and F-score 0, CD / EMD / ADD-S /
ICP-Rot at their caps), so that a failure lowers its scene's means instead of dropping the
scene. For every object ``k`` of the scene with index ``i``, ``samples`` area-weighted surface
points are drawn from the canonical mesh with ``numpy.random.default_rng([seed, i, k])`` (the
same stream for prediction and ground truth, so that identical meshes give identical samples)
and posed by the node's Sim(3).

- **Evaluation frame.** The world frame ``c2w`` of ``gt/camera.json`` (Z-up; column scales
  stripped, so it is rigid), as the release evaluates; the camera frame when there is no
  ``c2w`` or when asked for. The yaw sweep of the robust ICP turns about the frame's up axis.
- **Object geometry** (CD, FS@0.1, EMD). Each object's two point sets are normalised
  independently per axis into ``[-0.95, 0.95]^3`` (the release's normalisation), the prediction
  is aligned to the ground truth by :func:`~mirascene.evaluate.robust_icp.robust_icp`, then
  CD (squared form), FS@``tau`` on all samples and EMD on the first ``emd_samples`` of each.
- **Scene layout, 3D-IoU.** Each scene is normalised by its own bounding box (centre at the
  origin, longest side 1), all placed predicted objects are merged, one robust ICP from them to
  the same ground-truth objects is applied to every predicted object, then the IoU of each object's
  axis-aligned box (the box of its posed vertices, i.e. of its surface) with its GT box.
  A box's longest side depends on the scene's orientation, so (``renormalize``) the aligned
  prediction is normalised again by its box, now seen in the GT's orientation, and aligned
  once more, for up to 3 rounds: a prediction moved by any global similarity then scores ~1.
- **Scene layout, ADD-S, ICP-Rot, 2D-IoU** on the posed objects with no alignment, as the
  release computes them: ADD-S and ICP-Rot on the samples, the GT diameter being that of the
  GT posed mesh; 2D-IoU of the two silhouettes of each object alone (amodal), rendered from
  the case's calibrated camera (:func:`mirascene.render.render`).

Scene means average the objects' finite values (placed or not); :func:`summarize` weighs
scenes equally.

This is the default protocol (``ours``). ``EvaluationConfig.preset("release")`` follows the
official release's evaluator instead where the two differ (its sampler and sampled diameter,
EMD after isotropic normalisation and a plain ICP, estimated fine-ICP normals and its second
alignment space, 3D-IoU of the posed samples' boxes with no alignment, 2D-IoU rays through
the pixel corners, no clipping): :mod:`mirascene.evaluate.release`, docs/metrics.md.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from mirascene.evaluate.alignment import (
    EvaluationFrame,
    evaluation_frame,
    layout_iou,
    object_geometry,
    silhouettes,
)
from mirascene.evaluate.correspondence import CorrespondenceResult, evaluate_correspondence
from mirascene.evaluate.metrics import (
    IcpRotation,
    add_s,
    diameter,
    icp_rotation_error,
    mask_iou,
)
from mirascene.evaluate.occlusion import with_occlusion
from mirascene.evaluate.pairing import MISSING, PLACED, pair_objects, posed_vertices
from mirascene.evaluate.release import corner_ray_camera, make_sampler
from mirascene.evaluate.release import object_geometry as release_geometry
from mirascene.evaluate.robust_icp import RobustIcpResult, robust_icp
from mirascene.evaluate.settings import PROTOCOLS, RELEASE, EvaluationConfig
from mirascene.geometry.types import PinholeCamera

__all__ = [
    "HIGHER_IS_BETTER",
    "METRICS",
    "PROTOCOLS",
    "RELEASE",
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
DEFAULT_CONFIG = EvaluationConfig()
"""The default settings (this project's protocol, ``EvaluationConfig.preset("ours")``)."""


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
    """Stage of the object's robust ICP (``fine``, ``coarse``, ``identity``, ``none``; ``missing``
    when the prediction lacks the object)."""
    placed: bool = True
    """Whether the prediction has the object (False: its values are the worst-case ones)."""
    status: str = PLACED
    """``ok`` where placed; else why not (``poses.json``'s status, e.g. ``failed``, or
    ``missing``)."""
    occlusion: float = float("nan")
    """The GT object's occlusion ``1 - visible / amodal`` pixels (the case's
    ``gt/occlusion.json``; NaN without one), the key of :mod:`mirascene.evaluate.occlusion`."""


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
    false_positives: int = 0
    """Predicted objects matched to no ground-truth object (matching by masks; not scored)."""
    matching: dict | None = None
    """The mask matching (:meth:`~mirascene.evaluate.matching.MaskMatching.to_dict`), if any."""

    def mean(self, metric: str) -> float:
        """Mean of ``metric`` over the objects with a finite value (NaN if none)."""
        values = np.array([getattr(o, metric) for o in self.objects], dtype=np.float64)
        values = values[np.isfinite(values)]
        return float(values.mean()) if len(values) else float("nan")

    def means(self) -> dict[str, float]:
        return {m: self.mean(m) for m in METRICS}

    @property
    def placed(self) -> int:
        """Objects the prediction placed (of ``len(objects)``)."""
        return sum(o.placed for o in self.objects)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["layout"] = None if self.layout is None else np.asarray(self.layout).tolist()
        d["placed"] = self.placed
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
    """Scenes evaluated (every scene with a readable input, however many objects it placed)."""
    errors: int
    """Scenes whose input could not be read (error rows)."""
    objects: int
    """Ground-truth objects of the evaluated scenes."""
    means: dict[str, float]
    """Per metric, the mean over the evaluated scenes of their object means."""
    placed: int = 0
    """Objects of the evaluated scenes that the predictions placed (of ``objects``)."""
    false_positives: int = 0
    """Predicted objects of the evaluated scenes matched to no ground-truth object."""


def summarize(results: Sequence[SceneResult]) -> Summary:
    """Average each metric over the scenes without error, each scene counting once (its own
    object mean, failed objects included at their worst-case values), skipping scenes where it
    is NaN."""
    ok = [r for r in results if r.error is None]
    means = {}
    for m in METRICS:
        values = np.array([r.mean(m) for r in ok], dtype=np.float64)
        values = values[np.isfinite(values)]
        means[m] = float(values.mean()) if len(values) else float("nan")
    objects = sum(len(r.objects) for r in ok)
    fp = sum(r.false_positives for r in ok)
    return Summary(len(ok), len(results) - len(ok), objects, means, sum(r.placed for r in ok), fp)


def evaluate_scene(
    pred: Sequence,
    gt: Sequence,
    camera: PinholeCamera | None = None,
    c2w: np.ndarray | None = None,
    *,
    name: str = "scene",
    index: int = 0,
    config: EvaluationConfig = DEFAULT_CONFIG,
    status: Sequence[str] | None = None,
    align: Callable[..., RobustIcpResult] = robust_icp,
    rotation_error: Callable[..., IcpRotation] = icp_rotation_error,
) -> SceneResult:
    """All metrics of a predicted scene against its ground truth (module docstring).

    Args:
        pred: the placed predicted objects with ``.mesh`` (canonical ``trimesh.Trimesh``) and
            ``.pose`` (Sim3, canonical to camera), e.g. :class:`mirascene.formats.glb.SceneObject`;
            paired with ``gt`` by object id (:func:`~mirascene.evaluate.pairing.pair_objects`:
            any order, any subset, None entries allowed). A GT object without a prediction
            gets the worst-case values (:meth:`EvaluationConfig.worst`).
        gt: the ground-truth objects (same attributes), every one of them scored.
        camera: the calibrated input camera for 2D-IoU (None: 2D-IoU is NaN).
        c2w: ``(4, 4)`` camera-to-world of the ground truth (None: camera frame).
        name, index: the scene's name and its index among all scenes (seeds the samples).
        config: :class:`EvaluationConfig`.
        status: per GT object, why it is not placed (e.g. ``poses.json``'s ``failed``); default
            ``ok`` for a placed object, ``missing`` for the others. An object whose status is
            not ``ok`` is scored as not placed.
        align, rotation_error: the alignment primitives, called as
            ``align(source, target, up, target_normals, config.icp)`` and
            ``rotation_error(pred, gt, gt_diameter)`` (the benchmark swaps in Open3D's ICP).

    Raises:
        ValueError: when the scene is empty, on the pairing errors of ``pair_objects``, or a
            ``status`` whose length is not ``len(gt)``.
    """
    t0 = time.perf_counter()
    if len(gt) == 0:
        raise ValueError("the ground-truth scene has no objects")
    paired = pair_objects(pred, gt)
    if status is not None and len(status) != len(gt):
        raise ValueError(f"status: {len(status)} entries for {len(gt)} ground-truth objects")
    states = [
        (PLACED if p is not None else MISSING) if status is None else str(status[k])
        for k, p in enumerate(paired)
    ]
    placed = [k for k, p in enumerate(paired) if p is not None and states[k] == PLACED]
    states = [s if k in placed or s != PLACED else MISSING for k, s in enumerate(states)]
    cfg, frame = config, evaluation_frame(c2w, config.frame)
    pred_in = [paired[k] for k in placed]
    gt_in = [gt[k] for k in placed]
    sample = make_sampler(cfg, name, index)
    ps = [sample(o, cfg.samples, k, "pred") for o, k in zip(pred_in, placed)]
    gs = [sample(o, cfg.samples, k, "gt") for o, k in zip(gt_in, placed)]
    pv = [posed_vertices(o) for o in pred_in]
    gv = [posed_vertices(o) for o in gt_in]
    if cfg.diameter_samples:  # the release: of GT samples, else of the vertices (exact)
        gd = [
            sample(o, cfg.diameter_samples, k, "gt_diameter").points for o, k in zip(gt_in, placed)
        ]
    else:
        gd = gv

    if (cfg.emd, cfg.fine_normals, cfg.icp_spaces) == ("aligned", "faces", "joint"):
        geometry = [object_geometry(p, g, frame, cfg, align) for p, g in zip(ps, gs)]
    else:  # any of the release's options (mirascene.evaluate.release)
        pairs = [(None, None)] * len(placed)
        if cfg.emd == "release":
            pairs = [
                (sample(p, cfg.emd_samples, k, "pred_emd"), sample(g, cfg.emd_samples, k, "gt_emd"))
                for p, g, k in zip(pred_in, gt_in, placed)
            ]
        geometry = [release_geometry(p, g, frame, cfg, align, e) for p, g, e in zip(ps, gs, pairs)]
    iou_3d, layout = np.zeros(0), None
    if placed:
        if cfg.box_points == "samples":
            pv, gv = [s.points for s in ps], [s.points for s in gs]
        iou_3d, layout = layout_iou(ps, gs, pv, gv, frame, cfg, align)
    iou_2d = np.full(len(placed), np.nan)
    if camera is not None and cfg.silhouettes and placed:
        cam = corner_ray_camera(camera) if cfg.pixel_rays == "corner" else camera
        iou_2d = mask_iou(silhouettes(pred_in, cam), silhouettes(gt_in, cam))
    worst = cfg.worst()
    values = {k: dict(worst, alignment=MISSING) for k in range(len(gt))}
    if camera is None or not cfg.silhouettes:
        for v in values.values():
            v["iou_2d"] = float("nan")
    for j, k in enumerate(placed):
        d = float(diameter(gd[j]))
        cd, fs, emd, stage = geometry[j]
        v = {
            "cd": cd,
            "fscore": fs,
            "emd": emd,
            "iou_3d": float(iou_3d[j]),
            "icp_rot": rotation_error(ps[j].points, gs[j].points, d).degrees,
            "iou_2d": float(iou_2d[j]),
            "add_s": float(add_s(ps[j].points, gs[j].points, d)),
        }
        if cfg.clip_to_caps:  # "not x > cap" keeps NaN (an invalid ICP-Rot stays NaN)
            v = {
                m: worst[m] if m not in HIGHER_IS_BETTER and x > worst[m] else x
                for m, x in v.items()
            }
        values[k] = dict(v, alignment=stage)
    objects = tuple(
        ObjectResult(
            index=k,
            name=str(getattr(gt[k], "name", f"object_{k:03d}")),
            placed=k in placed,
            status=states[k],
            **values[k],
        )
        for k in range(len(gt))
    )
    seconds = time.perf_counter() - t0
    return SceneResult(name, index, objects, None, frame.name, layout, seconds)


def evaluate_case(
    case_dir: str | Path,
    pred_scene: str | Path,
    *,
    index: int = 0,
    config: EvaluationConfig = DEFAULT_CONFIG,
    poses: str | Path | None = None,
) -> SceneResult:
    """:func:`evaluate_scene` of ``pred_scene`` (a ``scene.glb``, with the ``poses.json`` beside
    it or ``poses``; :func:`~mirascene.evaluate.pairing.read_prediction`) against the case
    folder ``case_dir`` (``gt/scene_camera.glb``, ``gt/camera.json``, its camera). Objects the
    prediction lacks are scored at the worst-case values; only an unreadable or missing input
    becomes the result's ``error`` (instead of an exception), and so does a prediction folder
    whose files disagree with the run its ``poses.json`` records
    (:func:`mirascene.formats.manifest.check_folder`: a file of another run, a changed or missing
    file)."""
    from mirascene.evaluate.matching import by_masks, read_matched_case
    from mirascene.evaluate.pairing import read_prediction
    from mirascene.formats.cases import read_case
    from mirascene.formats.manifest import check_folder

    case_dir, pred_scene = Path(case_dir), Path(pred_scene)
    try:
        check_folder(pred_scene.parent if poses is None else Path(poses).parent)
        case = read_case(case_dir, strict_gt=False)
        if case.objects is None:
            raise ValueError(f"{case_dir / 'gt' / 'scene_camera.glb'}: missing")
        matching = None
        if by_masks(config.matching, pred_scene.parent if poses is None else Path(poses).parent):
            pred, matching = read_matched_case(pred_scene, case, poses, config.match_iou)
        else:
            pred = read_prediction(pred_scene, case.objects, poses)
        result = evaluate_scene(
            pred.objects,
            case.objects,
            case.camera,
            case.c2w,
            name=case_dir.name,
            index=index,
            config=config,
            status=pred.status,
        )
        if case.occlusion is not None:  # each GT object's occlusion, for the bucket tables
            result = with_occlusion(result, case.occlusion)
        if matching is None:
            return result
        fp = len(matching.false_positives)
        return replace(result, false_positives=fp, matching=matching.to_dict())
    except ValueError as err:  # includes numpy's LinAlgError
        return SceneResult(case_dir.name, index, error=str(err))
