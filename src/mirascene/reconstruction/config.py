"""Settings of the reconstruction stages (:class:`ReconstructionConfig`) and the align stage's
solvers: light to import (configs only), so that the command line builds its options without
importing the pipeline."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

from mirascene.geometry.config import AlignConfig, CorrespondenceConfig
from mirascene.physics.config import PhysicsConfig

Solver = Literal["umeyama", "ransac", "irls", "joint"]
"""The align stage's solver: one per-object method of :func:`estimate_similarity`, or the joint
shared-up solver on top of per-object RANSAC fits."""
SOLVERS: tuple[str, ...] = ("umeyama", "ransac", "irls", "joint")


@dataclass(frozen=True)
class ReconstructionConfig:
    """Settings of the reconstruction stages."""

    ccm_resolution: int = 296
    """``R`` of the object crops (the model's CCM resolution)."""
    box_factor: float = 1.2
    """Crop side over the longest side of the mask's bounding box."""
    solver: Solver = "ransac"
    """``ransac`` (the paper's), ``umeyama`` (plain least squares) or ``irls`` (Huber) per
    object, or ``joint``: the shared-up solver on top of per-object RANSAC fits. Objects whose
    pose is decoded from the layout stream (the baselines) take that pose instead."""
    correspondence: CorrespondenceConfig = field(default_factory=CorrespondenceConfig)
    """Correspondence filters (near-origin, depth edges)."""
    align: AlignConfig = field(default_factory=AlignConfig)
    """Robust similarity fitting."""
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    """Stage ``physics`` after align: floor, support and gravity, no interpenetration."""


def config_for_predictor(predictor, **fields) -> ReconstructionConfig:
    """``ReconstructionConfig(**fields)`` with the crop size and RANSAC inlier tolerance that
    ``predictor`` asks for, where it names them (``ccm_resolution``, ``align_alpha``: a model
    checkpoint does, the oracle names neither); ``fields`` win over the predictor."""
    config = ReconstructionConfig(**fields)
    r = getattr(predictor, "ccm_resolution", None)
    if r is not None and "ccm_resolution" not in fields:
        config = replace(config, ccm_resolution=r)
    alpha = getattr(predictor, "align_alpha", None)
    if alpha is not None and "align" not in fields:
        config = replace(config, align=replace(config.align, alpha=alpha))
    return config


__all__ = ["SOLVERS", "ReconstructionConfig", "Solver", "config_for_predictor"]
