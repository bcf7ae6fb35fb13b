"""Rendered views of the data engine and the per-object samples cut from them.

``object_view`` renders one canonical asset alone from a random orbit (pre-training data);
``scene_view`` places 2 to 8 assets on a ground plane with random yaw and scale and renders them
from a random camera (fine-tuning and benchmark data). ``object_samples`` cuts every visible
object of a view into an :class:`~mirascene.data.types.ObjectSample`: the crop at the preset's CCM
resolution, the crop-space CCM target with its validity, the crop's point map, the complete
occupancy and the ground-truth pose (paper, Sec. "Training Pipeline"; Appendix "Data
Construction Details").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mirascene.assets.types import Asset, PosedObject
from mirascene.data.config import DataConfig
from mirascene.data.layout import (
    compose,
    fitting_distance,
    group_sphere,
    look_at,
    orbit_eye,
    place_on_ground,
)
from mirascene.data.types import ObjectSample
from mirascene.geometry.crop import crop_box_from_mask, crop_image
from mirascene.geometry.types import PinholeCamera, Sim3
from mirascene.render import Background, RenderResult, ground_plane, render

Occupancy = Callable[[Asset], np.ndarray]
"""Returns the ``(N, N, N)`` canonical occupancy of an asset (cached by the caller)."""


@dataclass(frozen=True, eq=False)
class View:
    """One rendered view and what is in it."""

    result: RenderResult
    camera: PinholeCamera
    assets: tuple[Asset, ...]
    poses: tuple[Sim3, ...]
    """Canonical-to-camera transform of each asset."""
    world_to_camera: Sim3
    """Rigid transform from the Z-up world (ground plane z = 0) to the camera."""
    name: str


def _camera(rng: np.random.Generator, cfg: DataConfig) -> PinholeCamera:
    fov = np.deg2rad(rng.uniform(*cfg.fov_deg))
    return PinholeCamera.from_fov(fov, cfg.image_size, cfg.image_size)


def object_view(asset: Asset, rng: np.random.Generator, cfg: DataConfig, name: str) -> View:
    """One asset alone at the world origin, seen from a random azimuth, elevation, distance and
    field of view, over a random background."""
    camera = _camera(rng, cfg)
    radius = float(np.linalg.norm(np.abs(asset.mesh.bounds).max(0)))  # bounding sphere, origin
    dist = fitting_distance(radius, camera.fov_x) * rng.uniform(*cfg.distance_margin)
    eye = orbit_eye(
        np.zeros(3),
        rng.uniform(0, 2 * np.pi),
        np.deg2rad(rng.uniform(*cfg.elevation_deg)),
        dist,
    )
    w2c = look_at(eye, np.zeros(3))
    pose = compose(w2c, Sim3.identity())
    result = render([PosedObject(asset.mesh, pose)], camera, background=Background.random(rng))
    return View(result, camera, (asset,), (pose,), w2c, name)


def scene_view(assets: list[Asset], rng: np.random.Generator, cfg: DataConfig, name: str) -> View:
    """Assets placed on the ground plane without interpenetration, a camera at a random
    elevation and azimuth that frames the group; the floor is rendered as environment.

    Objects with fewer than ``cfg.min_visible_pixels`` visible pixels are dropped and the view
    is rendered again without them, so every object of the result can be reconstructed.
    """
    placements = place_on_ground(rng, [a.mesh.bounds for a in assets], cfg.object_size)
    heights = [p.scale * float(a.mesh.extents[2]) for p, a in zip(placements, assets)]
    centre, radius = group_sphere(placements, heights)
    camera = _camera(rng, cfg)
    dist = fitting_distance(radius, camera.fov_x) * rng.uniform(0.85, 1.15)
    eye = orbit_eye(
        centre,
        rng.uniform(0, 2 * np.pi),
        np.deg2rad(rng.uniform(*cfg.scene_elevation_deg)),
        dist,
    )
    w2c = look_at(eye, centre)
    floor_mesh = ground_plane(size=20 * radius + dist)
    floor_mesh.apply_translation([centre[0], centre[1], 0.0])  # under the group, on z = 0
    floor = PosedObject(floor_mesh, w2c, _floor_colour(rng))
    background = Background.random(rng)
    keep = list(range(len(assets)))
    while True:  # ends: each round drops an object, and an empty view has nothing to drop
        poses = [compose(w2c, placements[k].pose) for k in keep]
        objects = [PosedObject(assets[k].mesh, p) for k, p in zip(keep, poses)]
        result = render(objects, camera, environment=[floor], background=background)
        visible = result.masks.sum((1, 2))
        small = visible < cfg.min_visible_pixels
        if not small.any():
            break
        keep = [k for k, s in zip(keep, small) if not s]
    return View(result, camera, tuple(assets[k] for k in keep), tuple(poses), w2c, name)


def object_samples(view: View, cfg: DataConfig, occupancy: Occupancy) -> list[ObjectSample]:
    """Every object of ``view`` with at least one visible pixel, as training samples."""
    res, cam = view.result, view.camera
    image, pcm = image_uint8(res), zero_filled_pcm(res)
    out = []
    for k, (asset, pose) in enumerate(zip(view.assets, view.poses)):
        mask = res.instance == k
        if not mask.any():
            continue
        box = crop_box_from_mask(mask, cfg.ccm_resolution, cfg.box_factor)
        crop_rgb = crop_image(image.astype(np.float32), box, "bilinear")
        amodal = int(res.amodal[k].sum())
        out.append(
            ObjectSample(
                image=image,
                mask=mask,
                box=box,
                crop_image=np.clip(np.rint(crop_rgb), 0, 255).astype(np.uint8),
                crop_mask=crop_image(mask, box, "nearest"),
                crop_ccm=crop_image(res.ccm[k], box, "nearest").astype(np.float32),
                crop_ccm_valid=crop_image(res.ccm_valid[k], box, "nearest"),
                crop_pcm=crop_image(pcm, box, "nearest"),
                occupancy=occupancy(asset),
                pose=pose,
                camera=cam,
                asset=asset.name,
                family=asset.family,
                occlusion=float(1.0 - mask.sum() / amodal) if amodal else 0.0,
                view=view.name,
                index=k,
            )
        )
    return out


def occlusion_rates(visible: np.ndarray, amodal: np.ndarray) -> np.ndarray:
    """``(K,)`` occlusion ``o_k = 1 - |V_k| / |A_k|`` of visible masks ``V (K, H, W)`` and
    amodal masks ``A (K, H, W)`` (pixel counts inside the image); 0 where ``A_k`` is empty."""
    v = np.asarray(visible, bool).reshape(len(visible), -1).sum(1)
    a = np.asarray(amodal, bool).reshape(len(amodal), -1).sum(1)
    return np.where(a > 0, 1.0 - v / np.maximum(a, 1), 0.0)


def image_uint8(res: RenderResult) -> np.ndarray:
    """``(H, W, 3)`` uint8 of a render's RGB (rounded)."""
    return np.clip(np.rint(res.rgb * 255.0), 0, 255).astype(np.uint8)


def zero_filled_pcm(res: RenderResult) -> np.ndarray:
    """``(H, W, 3)`` float32 point map of a render, 0 where no surface was hit."""
    return np.where((res.depth > 0)[..., None], np.nan_to_num(res.pcm), 0.0).astype(np.float32)


def _floor_colour(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0.35, 0.85) * np.array([1.0, rng.uniform(0.85, 1.0), rng.uniform(0.7, 1.0)])


__all__ = [
    "Occupancy",
    "View",
    "image_uint8",
    "object_samples",
    "object_view",
    "occlusion_rates",
    "scene_view",
    "zero_filled_pcm",
]
