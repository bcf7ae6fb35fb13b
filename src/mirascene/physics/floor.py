"""The floor: the supporting plane of a scene, fitted to its point map.

Candidate pixels are the valid PCM pixels outside every object mask, each mask dilated by
``mask_margin`` pixels (depth at a mask border mixes object and floor), or the pixels of a
user's floor mask (the official release's ``floor_mask.png``) when one is given. A robust plane
(:func:`mirascene.geometry.plane.fit_plane`) is fitted to them with the inlier distance
``threshold x scene size``; the scene size is the diagonal of the box holding the valid points
of the objects' masks (all valid points when there are none; per axis the 1st to 99th
percentile, so a few far pixels do not set it). The plane is the floor
when it holds at least ``min_inlier_share`` of the candidates; it is oriented towards the camera.

:func:`floor_mesh` makes the square that ``scene.glb`` shows as the floor node.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from mirascene.geometry.plane import fit_plane
from mirascene.physics.config import FloorConfig
from mirascene.physics.types import Floor


def scene_size(pcm: np.ndarray, valid: np.ndarray) -> float:
    """Diagonal of the per-axis 1st-99th percentile box of the valid ``(H, W, 3)`` points
    (1.0 when there are none)."""
    p = np.asarray(pcm, dtype=np.float64)[np.asarray(valid, bool)]
    p = p[np.isfinite(p).all(axis=1)]
    if len(p) < 2:
        return 1.0
    lo, hi = np.percentile(p, [1, 99], axis=0)
    size = float(np.linalg.norm(hi - lo))
    return size if size > 0 else 1.0


def floor_candidates(
    masks: np.ndarray, valid: np.ndarray, margin: int, floor_mask: np.ndarray | None = None
) -> np.ndarray:
    """``(H, W)`` bool candidate floor pixels: ``floor_mask & valid`` when given, else the valid
    pixels outside every ``(K, H, W)`` mask dilated by ``margin`` pixels (square)."""
    valid = np.asarray(valid, bool)
    if floor_mask is not None:
        fm = np.asarray(floor_mask, bool)
        if fm.shape != valid.shape:
            raise ValueError(f"floor mask is {fm.shape[:2]}, image is {valid.shape}")
        return fm & valid
    masks = np.asarray(masks, bool)
    objects = masks.any(axis=0) if len(masks) else np.zeros_like(valid)
    if margin > 0 and objects.any():
        objects = ndimage.binary_dilation(objects, np.ones((2 * margin + 1,) * 2, bool))
    return valid & ~objects


def estimate_floor(
    pcm: np.ndarray,
    valid: np.ndarray,
    masks: np.ndarray,
    config: FloorConfig | None = None,
    floor_mask: np.ndarray | None = None,
) -> Floor:
    """The floor of a scene from its ``(H, W, 3)`` point map, ``(H, W)`` validity and
    ``(K, H, W)`` object masks (module docstring); a :class:`Floor` whose ``status`` says why
    when there is none."""
    cfg = config or FloorConfig()
    pcm = np.asarray(pcm, dtype=np.float64)
    valid = np.asarray(valid, bool) & np.isfinite(pcm).all(axis=-1)
    masks = np.asarray(masks, bool)
    on_objects = valid & masks.any(axis=0) if len(masks) else np.zeros_like(valid)
    size = scene_size(pcm, on_objects if on_objects.sum() >= 2 else valid)
    threshold = cfg.threshold * size
    cand = floor_candidates(masks, valid, cfg.mask_margin, floor_mask)
    source = "mask" if floor_mask is not None else "pixels"
    points = pcm[cand]
    n = len(points)

    def none(status: str, inliers: int = 0, rms: float = float("inf")) -> Floor:
        return Floor((0.0, 1.0, 0.0), 0.0, status, source, n, inliers, threshold, size, rms)

    if n < cfg.min_pixels:
        return none("insufficient")
    if n > cfg.max_points:
        rng = np.random.default_rng(cfg.seed)
        points = points[np.sort(rng.choice(n, cfg.max_points, replace=False))]
    fit = fit_plane(points, threshold, iterations=cfg.iterations, seed=cfg.seed)
    count = int(fit.inliers.sum())
    if not fit.ok:
        return none(fit.status, count)
    if count < cfg.min_pixels or count < cfg.min_inlier_share * len(points):
        return none("not a floor", count, fit.rms)
    centre = fit.project(points[fit.inliers].mean(axis=0))
    share = count / len(points)
    return Floor(
        normal=tuple(float(x) for x in fit.normal),
        offset=float(fit.offset),
        status="ok",
        source=source,
        candidates=n,
        inliers=round(share * n),
        threshold=threshold,
        scene_size=size,
        rms=fit.rms,
        centre=tuple(float(x) for x in centre),
    )


def floor_basis(normal: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation whose columns ``(e1, e2, n)`` are a right-handed frame with ``n``
    the floor normal (``e1`` as close to camera +X as ``n`` allows)."""
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = ref - (ref @ n) * n
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(n, e1), n], axis=1)


def floor_mesh(floor: Floor, centre: np.ndarray, half_size: float, color=(0.55, 0.55, 0.55)):
    """A square of side ``2 half_size`` in the floor plane centred at the projection of
    ``centre (3,)``, two triangles facing the camera side (``+n``), grey vertex colours; camera
    frame vertices (its node pose is the identity)."""
    import trimesh

    n = np.asarray(floor.normal, dtype=np.float64)
    c = np.asarray(centre, dtype=np.float64)
    c = c - floor.signed_distance(c) * n
    b = floor_basis(n)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64) * half_size
    vertices = c + corners @ b[:, :2].T
    faces = np.array([[0, 1, 2], [0, 2, 3]])  # counter-clockwise seen from +n (e1 x e2 = n)
    rgba = np.append(np.clip(np.asarray(color, dtype=np.float64), 0, 1), 1.0)
    colors = np.tile(np.round(rgba * 255).astype(np.uint8), (4, 1))
    return trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)


__all__ = ["estimate_floor", "floor_basis", "floor_candidates", "floor_mesh", "scene_size"]
