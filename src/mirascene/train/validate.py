"""Validation numbers of a run, each beside a trivial peer measured on the same batch (paper,
Sec. "Experiments", at training time).

Model numbers (means over the validation batch):

- ``occupancy_iou``: IoU of the predicted and true occupancy (the VAE's reconstruction from the
  posterior mean for stage ``vae``; the decoded *sampled* geometry latent otherwise);
- ``ccm_l1``: ``sum_{b, c, u in V} |C_hat - C| / (3 |V|)`` over the valid pixels ``V`` of the
  whole batch (canonical units);
- ``pose_iou``: 3D-IoU of the axis-aligned boxes of the object's occupied voxels placed by the
  true pose and by the recovered one (:func:`box_iou`). The CCM layout recovers it as the
  reconstruction pipeline does (:mod:`mirascene.reconstruction.pipeline`): the pairs of the sampled
  CCM and the
  crop's point map on the crop mask go through
  :func:`mirascene.geometry.extract_correspondences` (near-origin and depth-edge filters, the
  pipeline's :class:`~mirascene.geometry.config.CorrespondenceConfig`; the edge score is computed
  on the
  crop's point map, as the full scene's is not in the batch), then
  :func:`mirascene.geometry.estimate_similarity` (RANSAC, the pipeline's
  :class:`~mirascene.geometry.config.AlignConfig`). A fit whose status is not ``ok`` scores 0, as
  the
  pipeline would not place the object. Raw and Coord Cube decode their own pose;
- ``failed_fits`` (CCM layout): the share of objects whose fit failed;
- ``ccm_l1_best_yaw`` (CCM layout, a diagnostic): ``ccm_l1`` with each sample's CCM first turned
  about the canonical up axis by the angle that fits it best (:func:`ccm_l1_best_yaw`): what is
  left of the error once a yaw ambiguity (symmetric shapes, an unseen front) is forgiven.
- ``ccm_l1_symmetric`` (CCM layout): ``ccm_l1`` forgiving only the turns about the up axis that
  map the true shape onto itself (:func:`ccm_l1_symmetric`): a vase's or a lamp's canonical
  heading is not in any image, a chair's is.

Peers (what a model that learned nothing would score):

- ``mean_shape_iou``: IoU of the *training-set* mean shape (:func:`fit_mean_shape`) with each
  target;
- ``zero_ccm_l1``: the L1 of ``C = 0``, same normalisation as ``ccm_l1``;
- ``ccm_free_pose_iou``: box IoU of :func:`ccm_free_pose`, a pose from the crop's point map alone.

Everything random here comes from a generator seeded by the caller: validation never touches
the global RNG, so it does not change the run it measures.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from mirascene.evaluate.metrics import aabb_iou, bounding_box
from mirascene.geometry import estimate_similarity, extract_correspondences
from mirascene.geometry.config import AlignConfig, CorrespondenceConfig
from mirascene.geometry.types import Sim3, SimilarityFit
from mirascene.geometry.voxels import voxel_centers, yaw_symmetry_fits
from mirascene.model.flow import sample
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE

UPRIGHT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""Rotation of the CCM-free pose: canonical ``+X -> +X``, ``+Y -> -Z`` (away from the camera),
``+Z -> +Y`` (canonical up to the OpenGL camera's up); ``-90 deg`` about X, ``det = +1``."""


@dataclass(frozen=True)
class Validation:
    """Means over the validation samples; ``None`` where a number does not apply."""

    occupancy_iou: float
    """IoU of predicted and true occupancy."""
    ccm_l1: float | None = None
    """CCM layout only: mean absolute CCM error on valid pixels."""
    pose_iou: float | None = None
    """Co-generation stages: 3D-IoU of the recovered pose's box against the true one (failed
    fits score 0)."""
    failed_fits: float | None = None
    """CCM layout only: share of objects whose pose fit did not succeed."""
    mean_shape_iou: float | None = None
    """Peer of ``occupancy_iou``: the training-set mean shape (when one was given)."""
    zero_ccm_l1: float | None = None
    """Peer of ``ccm_l1``: the constant prediction ``C = 0``."""
    ccm_free_pose_iou: float | None = None
    """Peer of ``pose_iou``: :func:`ccm_free_pose` (centroid, extent, upright rotation)."""
    ccm_l1_best_yaw: float | None = None
    """CCM layout only, a diagnostic: :func:`ccm_l1_best_yaw` (``C = 0`` scores the same
    as in ``zero_ccm_l1``: it does not change under a yaw)."""
    ccm_l1_symmetric: float | None = None
    """CCM layout only: :func:`ccm_l1_symmetric`, the CCM error up to the turns that map the
    true shape onto itself (``C = 0`` scores ``zero_ccm_l1`` here too)."""

    def as_dict(self, prefix: str = "val/") -> dict[str, float]:
        return {prefix + k: v for k, v in asdict(self).items() if v is not None}


@dataclass(frozen=True, eq=False)
class MeanShape:
    """The thresholded mean occupancy of a training set (:func:`fit_mean_shape`)."""

    occupancy: torch.Tensor
    """``(N, N, N)`` bool: ``m >= level`` with ``m`` the mean training occupancy."""
    level: float
    """The threshold, chosen for the best mean IoU on the training samples."""
    train_iou: float
    """That mean IoU over the training samples."""
    samples: int
    """Training samples averaged."""


@dataclass(frozen=True, eq=False)
class PoseScores:
    """Per-object box IoUs of recovered poses (:func:`score_ccm_poses`)."""

    ious: np.ndarray
    """``(B,)`` box 3D-IoU, 0 where the fit failed."""
    failed: np.ndarray
    """``(B,)`` bool: the fit's status was not ``ok``."""


def occupancy_iou(logits: torch.Tensor, occupancy: torch.Tensor) -> float:
    """Mean over the batch of ``|pred n true| / |pred u true|`` with ``pred = logits > 0``
    (1 when both are empty)."""
    pred = (logits > 0).flatten(1)
    true = occupancy.bool().flatten(1)
    inter = (pred & true).sum(1).float()
    union = (pred | true).sum(1).float()
    return float(torch.where(union > 0, inter / union.clamp_min(1), 1.0).mean())


def ccm_l1(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> float:
    """``sum |pred - target| / (3 |V|)`` over the valid pixels ``V`` of the batch.

    ``pred``, ``target``: ``(B, 3, R, R)``; ``valid``: ``(B, 1, R, R)`` bool. 0 when no pixel is
    valid. ``ccm_l1(zeros, target, valid)`` is the ``C = 0`` peer.
    """
    valid = valid.bool().expand_as(target)
    if not valid.any():
        return 0.0
    return float((pred.float() - target.float()).abs()[valid].mean())


def ccm_l1_best_yaw(
    pred: torch.Tensor,
    target: torch.Tensor,
    valid: torch.Tensor,
    angles: int = 72,
    allowed: np.ndarray | None = None,
) -> float:
    """:func:`ccm_l1` after turning each sample's ``pred`` about the canonical up axis
    (``+Z``) by its best of ``angles`` evenly spaced yaws ``theta_k = 2 pi k / angles``:
    ``sum_b min_{k in K_b} sum_{c, u in V_b} |(R_z(theta_k) C_hat_u)_c - C_{u,c}| / (3 |V|)``.

    ``K_b`` is every ``k`` unless ``allowed (B, angles)`` bool names the turns per sample
    (:func:`ccm_l1_symmetric`); ``k = 0`` is always in it, so the result never exceeds
    :func:`ccm_l1`; a prediction right up to an allowed turn on the grid scores 0. Shapes as
    :func:`ccm_l1`.
    """
    valid = valid.bool()[:, 0]
    p, t = pred.float().permute(0, 2, 3, 1), target.float().permute(0, 2, 3, 1)
    theta = torch.arange(angles, dtype=torch.float64) * (2 * np.pi / angles)
    cos, sin = torch.cos(theta).float()[:, None], torch.sin(theta).float()[:, None]
    total, count = 0.0, 0
    for b in range(len(p)):
        pb, tb = p[b][valid[b]], t[b][valid[b]]  # (V, 3)
        if not len(pb):
            continue
        x = cos * pb[:, 0] - sin * pb[:, 1]  # (angles, V)
        y = sin * pb[:, 0] + cos * pb[:, 1]
        err = (x - tb[:, 0]).abs().sum(1) + (y - tb[:, 1]).abs().sum(1)
        if allowed is not None:
            err = err[torch.from_numpy(np.asarray(allowed[b], bool) | (np.arange(angles) == 0))]
        total += float(err.min()) + float((pb[:, 2] - tb[:, 2]).abs().sum())
        count += 3 * len(pb)
    return total / count if count else 0.0


def ccm_l1_symmetric(
    pred: torch.Tensor,
    target: torch.Tensor,
    valid: torch.Tensor,
    occupancy: torch.Tensor,
    angles: int = 72,
    min_fit: float = 0.98,
) -> float:
    """:func:`ccm_l1_best_yaw` forgiving only the turns the object's own shape cannot tell
    apart: those under which at least ``min_fit`` of its true occupancy ``(B, 1, N, N, N)``
    maps into itself grown by one voxel (:func:`~mirascene.geometry.voxels.yaw_symmetry_fits`).

    A shape of revolution (a vase, a lamp) forgives every turn, as no image can fix its
    canonical heading; a chair or a mug only turns within about a voxel of the identity. It is
    the symmetry-aware CCM error (cf. ADD-S for poses); ``C = 0`` scores the same as in
    :func:`ccm_l1`. Other shapes as :func:`ccm_l1`.
    """
    occ = occupancy[:, 0].cpu().numpy() > 0.5
    allowed = np.stack([yaw_symmetry_fits(o, angles) >= min_fit for o in occ])
    return ccm_l1_best_yaw(pred, target, valid, angles, allowed)


def fit_mean_shape(occupancy: torch.Tensor, chunk: int = 64) -> MeanShape:
    """The training-set mean shape, thresholded at its IoU-best level.

    With ``m_v = (1/B) sum_b o_{b,v}`` over the ``B`` training occupancies ``o_b`` and
    ``S(l) = {v : m_v >= l}``, the level is

        l* = argmax_{l in {m_v > 0}} (1/B) sum_b IoU(S(l), o_b)

    (ties go to the highest level). It is exact: voxels sorted by ``m`` make every ``S(l)`` a
    prefix, so ``|S n o_b|`` for all levels is one cumulative sum per sample.

    Args:
        occupancy: ``(B, 1, N, N, N)`` or ``(B, N, N, N)`` training occupancies (0/1).
        chunk: samples scored together (memory ``chunk * N^3`` doubles).

    Raises:
        ValueError: no sample, or every sample empty.
    """
    occ = occupancy.reshape(occupancy.shape[0], *occupancy.shape[-3:]).bool()
    if occ.shape[0] == 0:
        raise ValueError("validate.py: fit_mean_shape: no training occupancy given")
    b, shape = occ.shape[0], occ.shape[1:]
    flat = occ.flatten(1)
    counts = flat.sum(0)
    order = torch.sort(counts, descending=True, stable=True).indices
    c = counts[order]
    ends = torch.nonzero((c > 0) & torch.cat([c[1:] < c[:-1], c.new_ones(1, dtype=torch.bool)]))
    ends = ends[:, 0] + 1  # prefix lengths |S(l)| of the distinct positive levels
    if len(ends) == 0:
        raise ValueError("validate.py: fit_mean_shape: every training occupancy is empty")
    total = torch.zeros(len(ends), dtype=torch.float64)
    for i in range(0, b, chunk):
        part = flat[i : i + chunk][:, order].double()
        inter = part.cumsum(1)[:, ends - 1]
        union = ends.double() + part.sum(1, keepdim=True) - inter
        total += torch.where(union > 0, inter / union.clamp_min(1), 1.0).sum(0)
    best = int(torch.argmax(total))
    keep = torch.zeros_like(counts, dtype=torch.bool)
    keep[order[: int(ends[best])]] = True
    level = float(c[int(ends[best]) - 1]) / b
    return MeanShape(keep.reshape(shape), level, float(total[best]) / b, b)


def box_iou(occupancy: np.ndarray, true: Sim3, pred: Sim3) -> float:
    """3D-IoU of the boxes of the occupied voxel centres (``(N, N, N)``) under both poses (the
    unit cube's corners when nothing is occupied)."""
    points = voxel_centers(occupancy.shape[0])[occupancy > 0.5]
    if len(points) == 0:
        points = np.array(
            [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
        )
    a = bounding_box(true.apply(points))
    b = bounding_box(pred.apply(points))
    return float(aabb_iou(a, b))


def ccm_free_pose(points: np.ndarray) -> Sim3 | None:
    """A pose from the object's camera points ``P (N, 3)`` alone, with no CCM.

    ``t = mean(P)`` (the centroid), ``R = UPRIGHT`` (canonical ``+Z`` to camera ``+Y``,
    canonical ``+Y`` to camera ``-Z``) and ``s = ||max(P) - min(P)||_2 / sqrt(3)``: the
    canonical unit box's diagonal ``sqrt(3)`` scaled to the diagonal of the points'
    axis-aligned box. None without a finite point or with zero extent.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    p = p[np.isfinite(p).all(1)]
    if len(p) == 0:
        return None
    s = float(np.linalg.norm(p.max(0) - p.min(0))) / np.sqrt(3.0)
    return Sim3(s, UPRIGHT, p.mean(0)) if s > 0 else None


def recover_pose(
    ccm: np.ndarray,
    pcm: np.ndarray,
    mask: np.ndarray,
    correspondence: CorrespondenceConfig | None = None,
    align: AlignConfig | None = None,
) -> SimilarityFit:
    """The pipeline's pose of one object from its crop: CCM ``(3, R, R)``, point map
    ``(3, R, R)`` (0 where no surface) and mask ``(R, R)``; the fit's ``status`` says whether
    it succeeded. ``correspondence`` and ``align`` default to the pipeline's defaults (the
    fields of the same names of ``ReconstructionConfig``)."""
    pairs = extract_correspondences(
        np.moveaxis(ccm, 0, -1),
        np.moveaxis(pcm, 0, -1),
        np.asarray(mask, bool),
        config=correspondence or CorrespondenceConfig(),
    )
    return estimate_similarity(
        pairs.canonical, pairs.camera, "ransac", config=align or AlignConfig()
    )


def score_ccm_poses(
    ccm: torch.Tensor,
    batch: dict,
    correspondence: CorrespondenceConfig | None = None,
    align: AlignConfig | None = None,
) -> PoseScores:
    """Box IoUs of the poses :func:`recover_pose` finds from ``ccm (B, 3, R, R)`` and the
    batch's ``crop_pcm``, ``crop_mask``, occupancy and true pose; a failed fit scores 0."""
    ccm_np = ccm.float().cpu().numpy()
    pcm = batch["crop_pcm"].float().cpu().numpy()
    mask = _mask(batch)
    occ = batch["occupancy"][:, 0].cpu().numpy()
    ious, failed = [], []
    for c, p, m, o, t in zip(ccm_np, pcm, mask, occ, _true_poses(batch)):
        fit = recover_pose(c, p, m, correspondence, align)
        failed.append(not fit.ok)
        ious.append(box_iou(o, t, fit.transform) if fit.ok else 0.0)
    return PoseScores(np.array(ious, dtype=np.float64), np.array(failed, dtype=bool))


def ccm_free_pose_iou(batch: dict) -> float:
    """Mean box IoU of :func:`ccm_free_pose` on the crop point map's valid pixels (crop mask
    and depth ``-Z > 0``); an object without such a pixel scores 0."""
    pcm = batch["crop_pcm"].float().cpu().numpy()
    occ = batch["occupancy"][:, 0].cpu().numpy()
    ious = []
    for p, m, o, t in zip(pcm, _mask(batch), occ, _true_poses(batch)):
        pose = ccm_free_pose(p[:, m & (p[2] < 0)].T)
        ious.append(0.0 if pose is None else box_iou(o, t, pose))
    return float(np.mean(ious))


def mean_shape_iou(shape: torch.Tensor, occupancy: torch.Tensor) -> float:
    """Mean IoU of one ``(N, N, N)`` shape with every target ``(B, 1, N, N, N)``."""
    shape = torch.as_tensor(shape).to(occupancy.device).bool()
    if tuple(shape.shape) != tuple(occupancy.shape[-3:]):
        raise ValueError(
            f"validate.py: mean shape is {tuple(shape.shape)}, occupancy is "
            f"{tuple(occupancy.shape[-3:])}"
        )
    logits = (shape.float() - 0.5).expand_as(occupancy[:, 0])
    return occupancy_iou(logits, occupancy)


def _mask(batch: dict) -> np.ndarray:
    """``(B, R, R)`` bool object mask of the crops (the crop mask, else the CCM validity)."""
    m = batch["crop_mask"] if "crop_mask" in batch else batch["ccm_valid"]
    return m[:, 0].cpu().numpy() > 0.5


def _true_poses(batch: dict) -> list[Sim3]:
    s, r, t = (batch[k].double().cpu().numpy() for k in ("scale", "rotation", "translation"))
    return [Sim3(si, ri, ti) for si, ri, ti in zip(s, r, t)]


@torch.no_grad()
def validate_vae(
    vae: SparseStructureVAE, batch: dict, *, mean_shape: torch.Tensor | None = None
) -> Validation:
    """Occupancy IoU of the reconstruction from the posterior mean (and of ``mean_shape``
    ``(N, N, N)``, the peer, when given)."""
    occ = batch["occupancy"]
    peer = None if mean_shape is None else mean_shape_iou(mean_shape, occ)
    return Validation(occupancy_iou(vae.decode(vae.encode(occ).mean), occ), mean_shape_iou=peer)


@torch.no_grad()
def validate_cogen(
    model: CoGenModel,
    vae: SparseStructureVAE,
    batch: dict,
    steps: int,
    seed: int,
    *,
    mean_shape: torch.Tensor | None = None,
    correspondence: CorrespondenceConfig | None = None,
    align: AlignConfig | None = None,
) -> Validation:
    """Sample geometry and layout for ``batch`` (``steps`` Euler steps, the config's guidance)
    and score them and their peers (see the module docstring).

    Args:
        mean_shape: ``(N, N, N)`` bool training-set mean shape (:func:`fit_mean_shape`); None
            leaves ``mean_shape_iou`` out.
        correspondence, align: the pipeline's correspondence filters and alignment that
            recover the CCM layout's poses (default: the pipeline's defaults, with the
            model's ``layout.align_alpha`` as the inlier tolerance).
    """
    device = batch["occupancy"].device
    generator = torch.Generator(device).manual_seed(seed)
    out = sample(model, model.encode_conditions(batch), steps=steps, generator=generator)
    occ = batch["occupancy"]
    iou = occupancy_iou(vae.decode(out.geometry), occ)
    peers = {
        "mean_shape_iou": None if mean_shape is None else mean_shape_iou(mean_shape, occ),
        "ccm_free_pose_iou": ccm_free_pose_iou(batch),
    }
    if model.config.layout.kind == "ccm":
        ccm = model.layout.decode(out.layout).float()
        target, valid = batch["ccm"].float(), batch["ccm_valid"]
        align = align or AlignConfig(alpha=model.config.layout.align_alpha)
        scores = score_ccm_poses(ccm, batch, correspondence, align)
        return Validation(
            iou,
            ccm_l1(ccm, target, valid),
            float(scores.ious.mean()),
            float(scores.failed.mean()),
            zero_ccm_l1=ccm_l1(torch.zeros_like(target), target, valid),
            ccm_l1_best_yaw=ccm_l1_best_yaw(ccm, target, valid),
            ccm_l1_symmetric=ccm_l1_symmetric(ccm, target, valid, occ),
            **peers,
        )
    poses = model.layout.decode_pose(out.layout)
    true = _true_poses(batch)
    occ_np = occ[:, 0].cpu().numpy()
    ious = [0.0 if p is None else box_iou(o, t, p) for o, t, p in zip(occ_np, true, poses)]
    return Validation(iou, pose_iou=float(np.mean(ious)), **peers)


__all__ = [
    "UPRIGHT",
    "MeanShape",
    "PoseScores",
    "Validation",
    "box_iou",
    "ccm_free_pose",
    "ccm_free_pose_iou",
    "ccm_l1",
    "ccm_l1_best_yaw",
    "ccm_l1_symmetric",
    "fit_mean_shape",
    "mean_shape_iou",
    "occupancy_iou",
    "recover_pose",
    "score_ccm_poses",
    "validate_cogen",
    "validate_vae",
]
