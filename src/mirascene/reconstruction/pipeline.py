"""The ``Reconstructor``: one image, masks and depth in, a posed compositional scene out.

It reads as the data flow of docs/conventions.md, one line per arrow:

    crop -> predict -> paste -> correspond -> align -> mesh -> assemble

Prediction is a pluggable :class:`Predictor`. :class:`OraclePredictor` reads the CCM and the
occupancy off a case's ground truth (the CCM is ``T_k^-1 P(u)`` on the object's mask), so that
every other stage runs before a trained checkpoint exists. An object that fails (an empty mask,
too few correspondences) gets a failure status; the rest of the scene goes on.

With a ``cache_dir`` every per-object stage result is kept there under a key of its inputs
(:mod:`mirascene.reconstruction.stages`): a rerun loads what is done, a changed mask reruns only
that object's
stages, and ``force`` reruns the stages named and every stage after them.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from mirascene import __version__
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
from mirascene.geometry.types import ObjectCrop, Sim3
from mirascene.geometry.voxels import voxelize
from mirascene.physics.types import PhysicsResult
from mirascene.reconstruction.baselines import decoded_fit
from mirascene.reconstruction.config import SOLVERS, ReconstructionConfig
from mirascene.reconstruction.physics_stage import compute_physics, physics_result
from mirascene.reconstruction.stages import StageCache, digest, plain_mesh, stage_keys
from mirascene.reconstruction.types import ObjectPrediction, ReconstructedObject
from mirascene.vis.progress import progress


@dataclass(frozen=True, eq=False)
class SceneInput:
    """The user's input: an image, one mask per object and a depth source."""

    image: np.ndarray
    """``(H, W, 3)`` uint8 RGB."""
    masks: np.ndarray
    """``(K, H, W)`` bool."""
    depth: DepthMap
    floor_mask: np.ndarray | None = None
    """``(H, W)`` bool floor pixels (the release's ``floor_mask.png``), or None: the floor is
    fitted to the pixels outside every mask (stage ``physics``)."""

    def __post_init__(self) -> None:
        h, w = np.asarray(self.image).shape[:2]
        if np.asarray(self.masks).shape[1:] != (h, w):
            raise ValueError(f"masks are {np.asarray(self.masks).shape[1:]}, image is {(h, w)}")
        if self.depth.depth.shape != (h, w):
            raise ValueError(f"depth is {self.depth.depth.shape}, image is {(h, w)}")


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
    stages: dict = field(default_factory=dict)
    """Per stage: ``{"seconds", "computed": [k, ...], "cached": [k, ...]}`` (object indices)."""
    provenance: dict = field(default_factory=dict)
    """What made it: ``{"version", "config" (the resolved :class:`ReconstructionConfig`),
    "predictor" (its fingerprint: weights digest, sampling settings, seed)}``; written into
    ``report.json``."""
    physics: PhysicsResult | None = None
    """Stage ``physics``: the floor and each object's adjusted pose (None: switched off)."""

    def pose(self, index: int) -> Sim3 | None:
        """The pose object ``index`` is placed at: the adjusted one of stage ``physics`` where
        it ran, else the fitted one (None when the object has no fit)."""
        if self.physics is not None and self.physics.pose(index) is not None:
            return self.physics.pose(index)
        fit = self.objects[index].fit
        return None if fit is None else fit.transform


class Predictor(Protocol):
    """The ``predict`` stage: object ``index`` of ``scene``, cropped as ``crop``, to its
    prediction."""

    def __call__(self, scene: SceneInput, crop: ObjectCrop, index: int) -> ObjectPrediction: ...

    def fingerprint(self) -> str:
        """A string that changes whenever the predictions could change (weights hash, settings,
        seed); it goes into the keys of the cached stages."""
        ...


class OraclePredictor:
    """Ground-truth predictions of a scene with known poses and meshes (oracle mode).

    The full-image CCM of object ``k`` is ``T_k^-1 P(u)`` on its mask (the scene's), with
    ``P`` the point map of the GT ``depth``; it is cropped like a model's output (nearest), and
    the occupancy is the voxelised GT mesh (with ``exact_mesh`` the GT mesh is passed on too,
    so scores measure the layout stages alone).
    """

    def __init__(
        self,
        meshes: Sequence,
        poses: Sequence[Sim3],
        depth: DepthMap,
        *,
        occupancy_resolution: int = 64,
        exact_mesh: bool = True,
    ) -> None:
        self.meshes, self.poses, self.depth = list(meshes), list(poses), depth
        self.resolution, self.exact_mesh = occupancy_resolution, exact_mesh

    def fingerprint(self) -> str:
        d = self.depth
        return "oracle:" + digest(
            [p.matrix for p in self.poses],
            [(np.asarray(m.vertices), np.asarray(m.faces)) for m in self.meshes],
            (np.asarray(d.depth), np.asarray(d.valid, bool), d.camera.intrinsics),
            self.resolution,
            self.exact_mesh,
        )

    def __call__(self, scene: SceneInput, crop: ObjectCrop, index: int) -> ObjectPrediction:
        mask = np.asarray(scene.masks[index], bool) & self.depth.valid
        ccm = np.zeros((*mask.shape, 3), np.float32)
        ccm[mask] = self.poses[index].inverse().apply(self.depth.pcm[mask])
        return ObjectPrediction(
            occupancy=voxelize(self.meshes[index], self.resolution),
            ccm=crop_image(ccm, crop.box, "nearest"),
            ccm_valid=crop_image(mask, crop.box, "nearest"),
            mesh=self.meshes[index].copy() if self.exact_mesh else None,
        )


class Reconstructor:
    """``Reconstructor(predictor, config, cache_dir, force)(scene) -> Reconstruction``."""

    def __init__(
        self,
        predictor: Predictor,
        config: ReconstructionConfig | None = None,
        cache_dir: str | os.PathLike | None = None,
        force: Iterable[str] = (),
    ) -> None:
        self.predictor = predictor
        self.config = config or ReconstructionConfig()
        self.cache_dir, self.force = cache_dir, tuple(force)

    def __call__(self, scene: SceneInput) -> Reconstruction:
        keys = stage_keys(scene, self.config, self.predictor.fingerprint())
        run = StageCache(self.cache_dir, keys, self.force)
        crops = run("crop", _each(lambda k: self._crop(scene, k)))
        # lazily, object by object: each prediction is cached as it finishes (a kill keeps them)
        preds = run(
            "predict",
            lambda ks: (
                self._predict(scene, crops, k)
                for k in progress(ks, desc="predict", unit="object", leave=False)
            ),
        )
        pasted = run("paste", _each(lambda k: _paste(preds[k], crops[k], scene, k)))
        pairs = run("correspond", lambda ks: self._correspond(pasted, scene, ks))
        fits = run("align", lambda ks: self._align(pairs, ks, preds))
        meshes = run("mesh", _each(lambda k: _mesh(preds[k], fits[k], scene)))
        physics = None
        if self.config.physics.enabled and len(fits):  # the objects together: floor, contacts
            cfg = self.config.physics
            adjusted = run(
                "physics", lambda ks: compute_physics(scene, fits, meshes, pairs, cfg, ks)
            )
            physics = physics_result(adjusted)
        objects = tuple(map(_assemble, range(len(crops)), crops, fits, meshes, pairs))
        ccms, valid = _stack(pasted, scene.image.shape[:2])
        timings = {stage: r["seconds"] for stage, r in run.report.items()}
        provenance = {
            "version": __version__,
            "config": dataclasses.asdict(self.config),
            "predictor": self.predictor.fingerprint(),
        }
        return Reconstruction(objects, ccms, valid, timings, run.report, provenance, physics)

    def _crop(self, scene: SceneInput, k: int):
        cfg = self.config
        return _try(crop_object, scene.image, scene.masks[k], cfg.ccm_resolution, cfg.box_factor)

    def _predict(self, scene: SceneInput, crops: list, k: int) -> ObjectPrediction | None:
        return None if isinstance(crops[k], Exception) else self.predictor(scene, crops[k], k)

    def _correspond(self, pasted: list, scene: SceneInput, ks: list[int]) -> list:
        d, masks = scene.depth, np.asarray(scene.masks)
        ccms, valid = _stack([pasted[k] for k in ks], masks.shape[1:])
        return extract_scene_correspondences(
            ccms, d.pcm, masks[ks], valid, d.valid, self.config.correspondence
        )

    def _align(self, pairs: list, ks: list[int], preds: list | None = None) -> list:
        cfg = self.config
        if cfg.solver not in SOLVERS:
            raise ValueError(f"unknown solver {cfg.solver!r}; choose one of {', '.join(SOLVERS)}")
        decoded = {k: p.pose for k, p in enumerate(preds or ()) if _has_pose(p)}
        joint = cfg.solver == "joint" and not decoded  # couples the objects: refit them all
        method = "ransac" if cfg.solver == "joint" else cfg.solver
        fits = {  # a baseline's decoded pose is its fit; the solver fits the others' CCM pairs
            k: decoded_fit(decoded[k], pairs[k], cfg.align)
            if k in decoded
            else estimate_similarity(pairs[k].canonical, pairs[k].camera, method, config=cfg.align)
            for k in (range(len(pairs)) if joint else ks)
        }
        if joint and sum(f.ok for f in fits.values()) >= 2:
            joint_fit = estimate_joint_similarity(
                [p.canonical for p in pairs],
                [p.camera for p in pairs],
                initial=[fits[k] for k in range(len(pairs))],
                config=cfg.align,
            )
            fits = dict(enumerate(joint_fit.fits))
        return [fits[k] for k in ks]


def _has_pose(pred) -> bool:
    return pred is not None and pred.pose is not None


def _each(fn):
    """A stage computed object by object: ``fn(k)`` for each index ``k`` asked for."""
    return lambda ks: [fn(k) for k in ks]


def _try(fn, *args):
    try:
        return fn(*args)
    except ValueError as err:  # e.g. an empty mask: this object fails, the scene goes on
        return err


def _paste(pred, crop, scene: SceneInput, k: int) -> tuple[np.ndarray, np.ndarray]:
    hw = scene.image.shape[:2]
    if pred is None:
        return np.zeros((*hw, 3), np.float32), np.zeros(hw, bool)
    out = paste_crop(pred.ccm, crop.box, mask=scene.masks[k], valid=pred.ccm_valid)
    return out.values.astype(np.float32), out.valid


def _stack(pasted: list, hw) -> tuple[np.ndarray, np.ndarray]:
    if not pasted:
        return np.zeros((0, *hw, 3), np.float32), np.zeros((0, *hw), bool)
    return np.stack([p[0] for p in pasted]), np.stack([p[1] for p in pasted])


def _mesh(pred, fit, scene: SceneInput):
    """The canonical mesh, coloured from the image where posed; a plain mesh of arrays, so a
    cached one is the same as a computed one."""
    if pred is None:
        return None
    mesh = pred.mesh if pred.mesh is not None else occupancy_to_mesh(pred.occupancy)
    colors = mesh.visual.vertex_colors if mesh.visual.kind == "vertex" else None
    if len(mesh.faces) and fit is not None and fit.ok:
        d = scene.depth
        colors = project_vertex_colors(mesh, fit.transform, d.camera, scene.image, d.depth).colors
    return plain_mesh(mesh.vertices, mesh.faces, colors)


def _assemble(index, crop, fit, mesh, pairs) -> ReconstructedObject:
    n_pairs = len(pairs)
    if isinstance(crop, Exception):
        return ReconstructedObject(index, "failed", str(crop), None, None, 0)
    if mesh is None or len(mesh.faces) == 0:
        return ReconstructedObject(index, "failed", "empty predicted occupancy", mesh, fit, n_pairs)
    message = "" if fit.ok else f"alignment {fit.status} ({n_pairs} correspondences)"
    return ReconstructedObject(index, fit.status, message, mesh, fit, n_pairs)


__all__ = [
    "SOLVERS",
    "OraclePredictor",
    "Predictor",
    "Reconstruction",
    "ReconstructionConfig",
    "Reconstructor",
    "SceneInput",
]
