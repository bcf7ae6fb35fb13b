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
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Literal

import numpy as np

from mirascene.evaluate.alignment import (
    EvaluationFrame,
    evaluation_frame,
    layout_iou,
    object_geometry,
    posed_samples,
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
from mirascene.evaluate.robust_icp import RobustIcpConfig, RobustIcpResult, robust_icp
from mirascene.geometry.types import PinholeCamera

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
    """Surface sampling seed (with the scene and object index)."""
    icp: RobustIcpConfig = field(default_factory=RobustIcpConfig)
    """Settings of the robust ICP of the object and layout alignments."""
    cap_cd: float = 2.0
    """CD of an object the prediction lacks: ``2 d^2`` for a miss of ``d = 1`` by every point in
    both directions, ``d`` being about the half side (0.95) of the normalised object box
    ``[-0.95, 0.95]^3``; 5x the worst CD of unrelated shapes (0.39, docs/metrics.md)."""
    cap_emd: float = 1.0
    """EMD of an object the prediction lacks: every point moved by ``d = 1`` (as ``cap_cd``;
    unrelated shapes measure at most 0.78)."""
    cap_add_s: float = 1.0
    """ADD-S of an object the prediction lacks: a mean miss of one GT diameter (10x the usual
    0.1 d success threshold of ADD-S)."""
    cap_icp_rot: float = 180.0
    """ICP-Rot (degrees) of an object the prediction lacks: the largest rotation angle."""
    matching: Literal["auto", "id", "masks"] = "auto"
    """How predicted objects are paired with ground-truth ones: by object id, or by a
    Hungarian matching of their 2D masks (:mod:`mirascene.evaluate.matching`); ``auto``
    matches by masks when the prediction's ``masks/masks.json`` says a segmenter made them."""
    match_iou: float = 0.5
    """Least 2D mask IoU of a match (matching by masks)."""
    clip_to_caps: bool = True
    """Clip the CD, EMD, ADD-S and ICP-Rot of placed objects at the caps too, so that a cap is
    the worst value any object can get and leaving an object out never scores better than
    placing it (False: the raw values, as the release reports them)."""

    def __post_init__(self) -> None:
        if not 3 <= self.emd_samples <= self.samples:
            got = f"{self.emd_samples} and {self.samples}"
            raise ValueError(f"need 3 <= emd_samples <= samples, got {got}")
        if not (self.fscore_threshold > 0 and self.renormalize >= 0):
            raise ValueError("fscore_threshold must be > 0 and renormalize >= 0")
        if self.matching not in ("auto", "id", "masks") or not 0 < self.match_iou <= 1:
            got = f"{self.matching!r}, {self.match_iou}"
            raise ValueError(f"matching must be auto, id or masks with 0 < match_iou <= 1: {got}")
        if self.frame not in ("world", "camera"):
            raise ValueError(f"frame must be 'world' or 'camera', got {self.frame!r}")
        caps = (self.cap_cd, self.cap_emd, self.cap_add_s, self.cap_icp_rot)
        if not all(np.isfinite(c) and c > 0 for c in caps) or self.cap_icp_rot > 180:
            raise ValueError(f"caps must be finite and > 0 (ICP-Rot <= 180), got {caps}")

    def worst(self) -> dict[str, float]:
        """The values of an object the prediction lacks, per metric."""
        return {
            "cd": self.cap_cd,
            "fscore": 0.0,
            "emd": self.cap_emd,
            "iou_3d": 0.0,
            "icp_rot": self.cap_icp_rot,
            "iou_2d": 0.0,
            "add_s": self.cap_add_s,
        }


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
    config: EvaluationConfig = EvaluationConfig(),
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
    seeds = [[cfg.seed, index, k] for k in placed]
    ps = [posed_samples(o, cfg.samples, s) for o, s in zip(pred_in, seeds)]
    gs = [posed_samples(o, cfg.samples, s) for o, s in zip(gt_in, seeds)]
    pv = [posed_vertices(o) for o in pred_in]
    gv = [posed_vertices(o) for o in gt_in]

    geometry = [object_geometry(p, g, frame, cfg, align) for p, g in zip(ps, gs)]
    iou_3d, layout = np.zeros(0), None
    if placed:
        iou_3d, layout = layout_iou(ps, gs, pv, gv, frame, cfg, align)
    iou_2d = np.full(len(placed), np.nan)
    if camera is not None and cfg.silhouettes and placed:
        iou_2d = mask_iou(silhouettes(pred_in, camera), silhouettes(gt_in, camera))
    worst = cfg.worst()
    values = {k: dict(worst, alignment=MISSING) for k in range(len(gt))}
    if camera is None or not cfg.silhouettes:
        for v in values.values():
            v["iou_2d"] = float("nan")
    for j, k in enumerate(placed):
        d = float(diameter(gv[j]))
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
    config: EvaluationConfig = EvaluationConfig(),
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
