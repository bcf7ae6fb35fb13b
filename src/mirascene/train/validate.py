"""Validation numbers of a run (paper, Sec. "Experiments", at training time).

- ``occupancy_iou``: IoU of the predicted and true occupancy (the VAE's reconstruction from the
  posterior mean for stage ``vae``; the decoded *sampled* geometry latent otherwise);
- ``ccm_l1``: mean absolute error of the sampled CCM on the valid pixels (canonical units);
- ``pose_iou``: 3D-IoU of the axis-aligned boxes of the object's occupied voxels placed by the
  true pose and by the recovered one. The CCM layout recovers it with
  :func:`mirascene.geometry.estimate_similarity` from the sampled CCM to the crop's point map
  (valid pixels); Raw and Coord Cube decode their own pose.

Everything random here comes from a generator seeded by the caller: validation never touches
the global RNG, so it does not change the run it measures.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch

from mirascene.evaluate.metrics import aabb_iou, bounding_box
from mirascene.geometry import estimate_similarity
from mirascene.geometry.voxels import voxel_centers
from mirascene.model.flow import sample
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE
from mirascene.types import Sim3


@dataclass(frozen=True)
class Validation:
    """Means over the validation samples; ``None`` where a number does not apply."""

    occupancy_iou: float
    """IoU of predicted and true occupancy."""
    ccm_l1: float | None = None
    """CCM layout only: mean absolute CCM error on valid pixels."""
    pose_iou: float | None = None
    """Co-generation stages: 3D-IoU of the recovered pose's box against the true one."""

    def as_dict(self, prefix: str = "val/") -> dict[str, float]:
        return {prefix + k: v for k, v in asdict(self).items() if v is not None}


def occupancy_iou(logits: torch.Tensor, occupancy: torch.Tensor) -> float:
    """Mean over the batch of ``|pred n true| / |pred u true|`` with ``pred = logits > 0``
    (1 when both are empty)."""
    pred = (logits > 0).flatten(1)
    true = occupancy.bool().flatten(1)
    inter = (pred & true).sum(1).float()
    union = (pred | true).sum(1).float()
    return float(torch.where(union > 0, inter / union.clamp_min(1), 1.0).mean())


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


def _true_poses(batch: dict) -> list[Sim3]:
    s, r, t = (batch[k].double().cpu().numpy() for k in ("scale", "rotation", "translation"))
    return [Sim3(si, ri, ti) for si, ri, ti in zip(s, r, t)]


def _ccm_pose(ccm: np.ndarray, pcm: np.ndarray, valid: np.ndarray, seed: int) -> Sim3 | None:
    """Pose from one sampled CCM ``(3, R, R)`` and crop point map ``(3, R, R)``."""
    use = valid & np.any(pcm != 0, axis=0)
    if use.sum() < 3:
        return None
    fit = estimate_similarity(ccm[:, use].T, pcm[:, use].T, seed=seed)
    return fit.transform


@torch.no_grad()
def validate_vae(vae: SparseStructureVAE, batch: dict) -> Validation:
    """Occupancy IoU of the reconstruction from the posterior mean."""
    occ = batch["occupancy"]
    return Validation(occupancy_iou(vae.decode(vae.encode(occ).mean), occ))


@torch.no_grad()
def validate_cogen(
    model: CoGenModel, vae: SparseStructureVAE, batch: dict, steps: int, seed: int
) -> Validation:
    """Sample geometry and layout for ``batch`` (``steps`` Euler steps, the config's guidance)
    and score them (see the module docstring)."""
    device = batch["occupancy"].device
    generator = torch.Generator(device).manual_seed(seed)
    out = sample(model, model.encode_conditions(batch), steps=steps, generator=generator)
    occ = batch["occupancy"]
    iou = occupancy_iou(vae.decode(out.geometry), occ)
    occ_np = occ[:, 0].cpu().numpy()
    true = _true_poses(batch)
    ccm_l1 = None
    if model.config.layout.kind == "ccm":
        ccm = model.layout.decode(out.layout).float()
        valid = batch["ccm_valid"].bool().expand_as(ccm)
        err = (ccm - batch["ccm"].float()).abs()
        ccm_l1 = float(err[valid].mean()) if valid.any() else 0.0
        ccm_np, pcm_np = ccm.cpu().numpy(), batch["crop_pcm"].float().cpu().numpy()
        valid_np = batch["ccm_valid"][:, 0].cpu().numpy()
        poses = [
            _ccm_pose(c, p, v, seed + i)
            for i, (c, p, v) in enumerate(zip(ccm_np, pcm_np, valid_np))
        ]
    else:
        poses = model.layout.decode_pose(out.layout)
    ious = [0.0 if p is None else box_iou(o, t, p) for o, t, p in zip(occ_np, true, poses)]
    return Validation(iou, ccm_l1, float(np.mean(ious)))


__all__ = ["Validation", "box_iou", "occupancy_iou", "validate_cogen", "validate_vae"]
