"""Settings of the evaluation protocol (:mod:`mirascene.evaluate.protocol`) and its two presets:
``ours``, the defaults, and ``release``, the official release's evaluator
(:mod:`mirascene.evaluate.release`; docs/metrics.md, "The two protocols")."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

__all__ = ["PROTOCOLS", "RELEASE", "EvaluationConfig", "RobustIcpConfig"]


@dataclass(frozen=True)
class RobustIcpConfig:
    """Settings of :func:`~mirascene.evaluate.robust_icp.robust_icp`; distances are fractions of
    the joint box's longest side.

    The defaults are those of the official release's evaluator.
    """

    voxel: float = 0.03
    """Voxel size of the downsampled clouds (seed and coarse stages)."""
    iterations: int = 80
    """Budget: seeds get ``max(10, it // 4)``, coarse ``max(10, it // 2)``, fine the rest."""
    yaw_candidates: int = 8
    """Rotations about the up axis, evenly spaced from 0."""
    yaw_pivot: Literal["box", "centroid"] = "box"
    """Where the yaw seeds turn: ``box``, about the joint bounding-box centre of source and
    target with no translation (the release's); ``centroid``, about the source centroid and
    then moved onto the target centroid (this project's earlier seeds, kept for comparison:
    when the two clouds' point densities differ, e.g. a prediction missing or thickening a
    part, the centroids do not correspond and the seed starts off by their offset)."""
    top_k: int = 3
    """Yaw candidates refined by a seed ICP."""
    trim: float = 0.2
    """Fraction of the largest nearest-neighbour distances dropped by the pre-score."""
    prescore_points: int = 2000
    """Stride subsample of each cloud for the pre-score."""
    coarse_distance: float = 2.5
    """Correspondence radius of seed and coarse ICP, in voxels."""
    fine_distance: float = 1.0
    """Correspondence radius of the fine point-to-plane ICP, in voxels (1.5 point-to-point)."""
    tukey: float = 1.5
    """Tukey loss width of the fine stage, in voxels."""
    normal_neighbours: int = 30
    """Neighbours of the PCA normal estimate (within ``3 voxel``)."""
    fine_points: int | None = None
    """Stride subsample of the source in the fine stage (None: all points)."""
    tolerance: float = 1e-6
    """Convergence: change of fitness and of inlier RMSE per iteration."""

    def __post_init__(self) -> None:
        if not (self.voxel > 0 and self.yaw_candidates >= 1 and 1 <= self.top_k):
            raise ValueError(f"need voxel > 0, yaw_candidates >= 1 and top_k >= 1: {self}")
        if not 0 <= self.trim < 1:
            raise ValueError(f"trim must be in [0, 1), got {self.trim}")
        if self.yaw_pivot not in ("box", "centroid"):
            raise ValueError(f"yaw_pivot must be 'box' or 'centroid', got {self.yaw_pivot!r}")


PROTOCOLS = ("ours", "release")
"""Names of the presets of :meth:`EvaluationConfig.preset`; ``ours`` is the default."""

RELEASE = {
    "sampler": "release",
    "diameter_samples": 4096,
    "emd": "release",
    "fine_normals": "estimated",
    "icp_spaces": "both",
    "layout_alignment": False,
    "box_points": "samples",
    "pixel_rays": "corner",
    "clip_to_caps": False,
}
"""The :class:`EvaluationConfig` fields of the release's protocol
(:mod:`mirascene.evaluate.release`); every other field keeps its default."""


@dataclass(frozen=True)
class EvaluationConfig:
    """Settings of the protocol; the defaults are this project's protocol (``ours``), which
    follows the paper's text; :meth:`preset` gives the release's (``release``)."""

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
    sampler: Literal["shared", "release"] = "shared"
    """Surface samples: ``shared``, ``default_rng([seed, scene index, object])``, one stream
    for prediction and GT; ``release``, trimesh's sampler seeded by the scene name, object and
    side, float32 (:func:`mirascene.evaluate.release.release_samples`)."""
    diameter_samples: int = 0
    """GT diameter (ADD-S, ICP-Rot) from this many surface samples (the release: 4096);
    0: exact, from the posed mesh's vertices."""
    emd: Literal["aligned", "release"] = "aligned"
    """EMD points: ``aligned``, the first ``emd_samples`` of CD / FS's per-axis normalised,
    robust-ICP aligned samples; ``release``, ``emd_samples`` samples of their own, normalised
    isotropically and aligned by a plain ICP (:func:`~mirascene.evaluate.release.release_emd`)."""
    fine_normals: Literal["faces", "estimated"] = "faces"
    """Target normals of the object robust ICP's fine stage: the GT's face normals, or
    estimated by local PCA (the release)."""
    icp_spaces: Literal["joint", "both"] = "joint"
    """Object robust ICP in the joint box only, or also with each cloud on its own box in
    ``[-1, 1]``, keeping the better (the release;
    :func:`~mirascene.evaluate.release.two_space_align`)."""
    box_points: Literal["vertices", "samples"] = "vertices"
    """3D-IoU boxes (and the layout normalisation) of the posed mesh vertices (exact), or of
    the surface samples (the release)."""
    pixel_rays: Literal["centre", "corner"] = "centre"
    """2D-IoU rays through the pixel centres, or through their top-left corners (the release's
    Open3D rays, :func:`~mirascene.evaluate.release.corner_ray_camera`)."""

    @staticmethod
    def preset(protocol: str = "ours", **fields) -> EvaluationConfig:
        """The settings of ``protocol`` (``ours``: the defaults; ``release``: the official
        release's evaluator, :data:`mirascene.evaluate.release.RELEASE`), then ``fields``."""
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
        return EvaluationConfig(**{**(RELEASE if protocol == "release" else {}), **fields})

    @property
    def protocol(self) -> str:
        """``ours`` or ``release`` when every field that :data:`RELEASE` names has that
        preset's value, else ``custom``."""
        for name in PROTOCOLS:
            ref = EvaluationConfig.preset(name)
            if all(getattr(self, f) == getattr(ref, f) for f in RELEASE):
                return name
        return "custom"

    def __post_init__(self) -> None:
        choices = {
            "sampler": ("shared", "release"),
            "emd": ("aligned", "release"),
            "fine_normals": ("faces", "estimated"),
            "icp_spaces": ("joint", "both"),
            "box_points": ("vertices", "samples"),
            "pixel_rays": ("centre", "corner"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                got = getattr(self, name)
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {got!r}")
        if not (self.diameter_samples == 0 or self.diameter_samples >= 2):
            raise ValueError(f"diameter_samples must be 0 or >= 2, got {self.diameter_samples}")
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
