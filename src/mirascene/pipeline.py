"""The ``Reconstructor``: one image, masks and depth in, a posed compositional scene out.

It reads as the data flow of DESIGN.md, one line per arrow:

    crop -> predict -> paste -> correspond -> align -> mesh -> assemble

Prediction is a pluggable :class:`Predictor`. :class:`OraclePredictor` reads the CCM and the
occupancy off a case's ground truth (the CCM is ``T_k^-1 P(u)`` on the object's mask), so that
every other stage runs before a trained checkpoint exists. An object that fails (an empty mask,
too few correspondences) gets a failure status; the rest of the scene goes on.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np

from mirascene.config import AlignConfig, CorrespondenceConfig
from mirascene.depth import DepthMap
from mirascene.geometry import (
    crop_image,
    crop_object,
    estimate_joint_similarity,
    estimate_similarity,
    extract_scene_correspondences,
    paste_crop,
)
from mirascene.geometry.meshing import occupancy_to_mesh, project_vertex_colors
from mirascene.geometry.voxels import voxelize
from mirascene.types import ObjectCrop, ObjectPrediction, ReconstructedObject, Sim3

Solver = Literal["independent", "joint"]


@dataclass(frozen=True, eq=False)
class SceneInput:
    """The user's input: an image, one mask per object and a depth source."""

    image: np.ndarray
    """``(H, W, 3)`` uint8 RGB."""
    masks: np.ndarray
    """``(K, H, W)`` bool."""
    depth: DepthMap

    def __post_init__(self) -> None:
        h, w = np.asarray(self.image).shape[:2]
        if np.asarray(self.masks).shape[1:] != (h, w):
            raise ValueError(f"masks are {np.asarray(self.masks).shape[1:]}, image is {(h, w)}")
        if self.depth.depth.shape != (h, w):
            raise ValueError(f"depth is {self.depth.depth.shape}, image is {(h, w)}")


@dataclass(frozen=True)
class ReconstructionConfig:
    """Settings of the reconstruction stages."""

    ccm_resolution: int = 296
    """``R`` of the object crops (the model's CCM resolution)."""
    box_factor: float = 1.2
    """Crop side over the longest side of the mask's bounding box."""
    solver: Solver = "independent"
    """Per-object RANSAC fits, or the joint shared-up solver on top of them."""
    correspondence: CorrespondenceConfig = field(default_factory=CorrespondenceConfig)
    """Correspondence filters (near-origin, depth edges)."""
    align: AlignConfig = field(default_factory=AlignConfig)
    """Robust similarity fitting."""


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """A reconstructed scene and the intermediate maps worth keeping."""

    objects: tuple[ReconstructedObject, ...]
    ccms: np.ndarray
    """``(K, H, W, 3)`` full-image CCMs (pasted predictions)."""
    ccm_valid: np.ndarray
    """``(K, H, W)`` bool."""
    timings: dict
    """Seconds per stage."""


class Predictor(Protocol):
    """The ``predict`` stage: one object crop (and its index) to its prediction."""

    def __call__(self, crop: ObjectCrop, index: int) -> ObjectPrediction: ...


class OraclePredictor:
    """Ground-truth predictions of a scene with known poses and meshes (oracle mode).

    The full-image CCM of object ``k`` is ``T_k^-1 P(u)`` on its mask; it is cropped like a
    model's output (nearest), and the occupancy is the voxelised GT mesh (with ``exact_mesh``
    the GT mesh is passed on too, so scores measure the layout stages alone).
    """

    def __init__(
        self,
        meshes: Sequence,
        poses: Sequence[Sim3],
        depth: DepthMap,
        masks: np.ndarray,
        occupancy_resolution: int = 64,
        exact_mesh: bool = True,
    ) -> None:
        self.meshes, self.poses = list(meshes), list(poses)
        self.depth, self.masks = depth, np.asarray(masks, bool)
        self.resolution, self.exact_mesh = occupancy_resolution, exact_mesh

    def __call__(self, crop: ObjectCrop, index: int) -> ObjectPrediction:
        mask = self.masks[index] & self.depth.valid
        ccm = np.zeros((*mask.shape, 3), np.float32)
        ccm[mask] = self.poses[index].inverse().apply(self.depth.pcm[mask])
        return ObjectPrediction(
            occupancy=voxelize(self.meshes[index], self.resolution),
            ccm=crop_image(ccm, crop.box, "nearest"),
            ccm_valid=crop_image(mask, crop.box, "nearest"),
            mesh=self.meshes[index].copy() if self.exact_mesh else None,
        )


class Reconstructor:
    """``Reconstructor(predictor, config)(scene) -> Reconstruction``."""

    def __init__(self, predictor: Predictor, config: ReconstructionConfig | None = None) -> None:
        self.predictor = predictor
        self.config = config or ReconstructionConfig()

    def __call__(self, scene: SceneInput) -> Reconstruction:
        t = _Clock()
        crops = t("crop", self._crop, scene)
        preds = t("predict", self._predict, crops)
        ccms, valid = t("paste", self._paste, preds, crops, scene)
        pairs = t("correspond", self._correspond, ccms, valid, scene)
        fits = t("align", self._align, pairs)
        meshes = t("mesh", lambda: [_mesh(p, f, scene) for p, f in zip(preds, fits)])
        objects = tuple(map(_assemble, range(len(crops)), crops, fits, meshes, pairs))
        return Reconstruction(objects, ccms, valid, t.seconds)

    def _crop(self, scene: SceneInput) -> list:
        cfg = self.config
        return [
            _try(crop_object, scene.image, m, cfg.ccm_resolution, cfg.box_factor)
            for m in scene.masks
        ]

    def _predict(self, crops: list) -> list:
        return [
            None if isinstance(c, Exception) else self.predictor(c, i) for i, c in enumerate(crops)
        ]

    def _paste(self, preds, crops, scene: SceneInput) -> tuple[np.ndarray, np.ndarray]:
        h, w = scene.image.shape[:2]
        out = [_paste(p, c, m, (h, w)) for p, c, m in zip(preds, crops, scene.masks)]
        if not out:
            return np.zeros((0, h, w, 3), np.float32), np.zeros((0, h, w), bool)
        return np.stack([o[0] for o in out]), np.stack([o[1] for o in out])

    def _correspond(self, ccms, valid, scene: SceneInput) -> list:
        d = scene.depth
        return extract_scene_correspondences(
            ccms, d.pcm, scene.masks, valid, d.valid, self.config.correspondence
        )

    def _align(self, pairs) -> list:
        cfg = self.config
        fits = [
            estimate_similarity(p.canonical, p.camera, "ransac", config=cfg.align) for p in pairs
        ]
        if cfg.solver == "joint" and sum(f.ok for f in fits) >= 2:
            fits = list(
                estimate_joint_similarity(
                    [p.canonical for p in pairs],
                    [p.camera for p in pairs],
                    initial=fits,
                    config=cfg.align,
                ).fits
            )
        return fits


class _Clock:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def __call__(self, stage: str, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        self.seconds[stage] = time.perf_counter() - t0
        return out


def _try(fn, *args):
    try:
        return fn(*args)
    except ValueError as err:  # e.g. an empty mask: this object fails, the scene goes on
        return err


def _paste(pred, crop, mask, hw) -> tuple[np.ndarray, np.ndarray]:
    if pred is None:
        return np.zeros((*hw, 3), np.float32), np.zeros(hw, bool)
    out = paste_crop(pred.ccm, crop.box, mask=mask, valid=pred.ccm_valid)
    return out.values.astype(np.float32), out.valid


def _mesh(pred, fit, scene: SceneInput):
    if pred is None:
        return None
    mesh = pred.mesh if pred.mesh is not None else occupancy_to_mesh(pred.occupancy)
    if len(mesh.faces) and fit is not None and fit.ok:
        colors = project_vertex_colors(
            mesh, fit.transform, scene.depth.camera, scene.image, scene.depth.depth, None
        )
        mesh.visual.vertex_colors = colors.colors
    return mesh


def _assemble(index, crop, fit, mesh, pairs) -> ReconstructedObject:
    n_pairs = len(pairs)
    if isinstance(crop, Exception):
        return ReconstructedObject(index, "failed", str(crop), None, None, 0)
    if mesh is None or len(mesh.faces) == 0:
        return ReconstructedObject(index, "failed", "empty predicted occupancy", mesh, fit, n_pairs)
    message = "" if fit.ok else f"alignment {fit.status} ({n_pairs} correspondences)"
    return ReconstructedObject(index, fit.status, message, mesh, fit, n_pairs)


__all__ = [
    "OraclePredictor",
    "Predictor",
    "Reconstruction",
    "ReconstructionConfig",
    "Reconstructor",
    "SceneInput",
]
