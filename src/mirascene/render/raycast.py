"""Exact ray-cast rendering: RGB, depth, instance ids, amodal masks, normals and CCMs.

:func:`render` casts one ray per pixel centre (:mod:`mirascene.render.intersect`: Embree picks
the first triangle, the hit is recomputed in float64 along the pixel's ray), so that for every
pixel ``u`` where object ``k = (s, R, t)`` is visible

    ``s R C(u) + t = P(u) = unproject_depth(depth)(u)``

holds to float32 rounding: the CCM ``C(u)`` is the canonical point of the very surface point
the depth map records. Colours come from :mod:`mirascene.render.shading` (Lambert + ambient
over the albedo of an override colour, vertex / face colours or a texture) and pixels that hit
nothing show a :class:`~mirascene.render.backgrounds.Background`.

References: the paper, Sec. "Pixel-Aligned Layout Representation" (CCM definition) and Appendix
"Data Construction Details" (CCMs "obtained from the rendered canonical object").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mirascene.assets.types import PosedObject
from mirascene.geometry.camera import unproject_depth
from mirascene.geometry.types import PinholeCamera
from mirascene.render.backgrounds import Background
from mirascene.render.intersect import Hits, Strategy, cast, cast_with_coverage
from mirascene.render.shading import DEFAULT_LIGHT, lambert, surface_albedo

__all__ = ["DepthView", "RenderResult", "render", "render_depth"]

WHITE = Background.plain((1.0, 1.0, 1.0))


@dataclass(frozen=True)
class DepthView:
    """Result of :func:`render_depth`."""

    depth: np.ndarray
    """``(H, W)`` float32 ``d = -Z`` of the first hit, 0 where nothing is hit."""
    instance: np.ndarray
    """``(H, W)`` int32 object index ``0..K-1``; -1 for the environment or nothing."""


def _depth_instance(hits: Hits, camera: PinholeCamera, k: int) -> tuple[np.ndarray, np.ndarray]:
    hw = camera.height * camera.width
    depth = np.zeros(hw, dtype=np.float32)
    depth[hits.pixel] = hits.depth
    instance = np.full(hw, -1, dtype=np.int32)
    instance[hits.pixel] = np.where(hits.item < k, hits.item, -1)
    shape = (camera.height, camera.width)
    return depth.reshape(shape), instance.reshape(shape)


def render_depth(
    objects: Sequence[PosedObject],
    camera: PinholeCamera,
    *,
    environment: Sequence[PosedObject] = (),
    strategy: Strategy = "instanced",
) -> DepthView:
    """Depth and instance ids only: the visible cast of :func:`render`, nothing else."""
    hits = cast([*objects, *environment], camera, strategy=strategy)
    return DepthView(*_depth_instance(hits, camera, len(objects)))


@dataclass(frozen=True, eq=False)
class RenderResult:
    """One rendered view (:func:`render`). ``K`` objects, image ``H x W``."""

    rgb: np.ndarray
    """``(H, W, 3)`` float32 in ``[0, 1]``: shaded surfaces over the background."""
    depth: np.ndarray
    """``(H, W)`` float32 ``d = -Z`` of the visible hit, 0 where nothing is hit."""
    instance: np.ndarray
    """``(H, W)`` int32 visible object ``0..K-1``; -1 for environment or nothing."""
    amodal: np.ndarray
    """``(K, H, W)`` bool: pixels whose ray hits object ``k`` cast alone (always contains
    ``masks[k]``); all False when rendered with ``amodal=False``."""
    ccm: np.ndarray
    """``(K, H, W, 3)`` float32 canonical ``xyz`` of the visible surface of object ``k``:
    ``s R ccm + t == pcm`` on ``ccm_valid``; 0 elsewhere."""
    ccm_valid: np.ndarray
    """``(K, H, W)`` bool, ``instance == k``."""
    normals: np.ndarray
    """``(H, W, 3)`` float32 unit camera-frame geometric normals facing the camera (objects and
    environment), 0 where nothing is hit."""
    camera: PinholeCamera

    @property
    def pcm(self) -> np.ndarray:
        """``(H, W, 3)`` float64 camera-frame point map, ``unproject_depth``; NaN off-surface."""
        return unproject_depth(self.depth, self.camera.intrinsics)

    @property
    def masks(self) -> np.ndarray:
        """``(K, H, W)`` bool visible masks ``instance == k`` (disjoint)."""
        k = self.ccm_valid.shape[0]
        return self.instance[None] == np.arange(k, dtype=np.int32)[:, None, None]


def render(
    objects: Sequence[PosedObject],
    camera: PinholeCamera,
    *,
    environment: Sequence[PosedObject] = (),
    background: Background = WHITE,
    light_direction: Sequence[float] | np.ndarray = DEFAULT_LIGHT,
    ambient: float = 0.35,
    amodal: bool = True,
    strategy: Strategy = "instanced",
) -> RenderResult:
    """Render posed objects (and optional environment meshes) exactly, by ray casting.

    Args:
        objects: the ``K`` objects; index ``k`` is their instance id.
        camera: pinhole camera; the meshes are already posed in its (OpenGL) frame.
        environment: further posed meshes (floor, walls): they occlude, are shaded and show in
            ``depth`` / ``normals``, but have instance -1 and no CCM or mask.
        background: colour of the pixels that hit nothing.
        light_direction: ``(3,)`` direction *towards* a directional light, camera frame.
        ambient: ambient term of :func:`mirascene.render.shading.lambert`.
        amodal: cast each object alone for its amodal mask (with ``combined``, one extra cast
            per object on the rays of its projected bounding box that hit something else; with
            ``instanced`` it comes with the visible cast); with False, ``amodal`` is all False.
        strategy: ``combined`` (one camera-frame Embree scene per view, one cast) or
            ``instanced`` (per-mesh canonical Embree scenes cached on the meshes, one cast per
            item on its bounding box; the default, never slower and much faster when meshes
            are reused); same result, see :mod:`mirascene.render.intersect`.

    Returns:
        :class:`RenderResult`.
    """
    items = [*objects, *environment]
    k, h, w = len(objects), camera.height, camera.width
    hits, coverage = cast_with_coverage(items, camera, strategy, k if amodal else 0)
    depth, instance = _depth_instance(hits, camera, k)

    normals = np.zeros((h * w, 3), dtype=np.float32)
    normals[hits.pixel] = hits.normals
    albedo = np.zeros((len(hits.pixel), 3))
    for idx, it in enumerate(items):
        sel = np.flatnonzero(hits.item == idx)
        if len(sel):
            albedo[sel] = surface_albedo(it.mesh, hits.face[sel], hits.barycentric[sel], it.color)
    rgb = background.image(h, w).reshape(-1, 3)
    rgb[hits.pixel] = lambert(albedo, hits.normals, light_direction, ambient)

    ccm = np.zeros((k, h * w, 3), dtype=np.float32)
    for idx, obj in enumerate(objects):
        sel = hits.item == idx
        ccm[idx, hits.pixel[sel]] = obj.pose.inverse().apply(hits.points[sel])
    valid = instance.reshape(1, h, w) == np.arange(k, dtype=np.int32)[:, None, None]
    amodal_masks = np.zeros((k, h * w), dtype=bool)
    for idx, pixels in enumerate(coverage):
        amodal_masks[idx, pixels] = True
    return RenderResult(
        rgb=np.clip(rgb, 0.0, 1.0).astype(np.float32).reshape(h, w, 3),
        depth=depth,
        instance=instance,
        amodal=amodal_masks.reshape(k, h, w),
        ccm=ccm.reshape(k, h, w, 3),
        ccm_valid=valid,
        normals=normals.reshape(h, w, 3),
        camera=camera,
    )
