"""Surface colour and shading of ray hits: albedo lookup and Lambert with ambient.

Albedo per hit, in order of precedence:

1. the ``PosedObject.color`` override;
2. a texture (trimesh ``TextureVisuals``): the UVs of the face's vertices interpolated with the
   hit's barycentrics, the base-colour image sampled bilinearly (:func:`sample_texture`), times
   the PBR ``baseColorFactor`` when the material is a ``PBRMaterial``; a material without an
   image gives its main colour;
3. colours (trimesh ``ColorVisuals``): vertex colours interpolated with the barycentrics, or
   the face colour;
4. :data:`GREY` otherwise.

Colour values are used as stored (display-referred, no sRGB linearisation) and alpha is
ignored. Shading: ``rgb = albedo * (a + (1 - a) max(0, n . l))`` with ``n`` the camera-facing
unit normal and ``l`` the unit direction towards a directional light (Lambert, 1760; the usual
rasteriser "ambient + diffuse" model), so a surface facing the light shows its full albedo.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["DEFAULT_LIGHT", "GREY", "lambert", "sample_texture", "surface_albedo"]

GREY = 0.7
"""Albedo of a mesh with neither an override colour nor its own colours."""
DEFAULT_LIGHT = (0.35, 0.6, 1.0)
"""Default direction towards the light, camera frame: from above right, behind the camera."""


def lambert(
    albedo: np.ndarray,
    normals: np.ndarray,
    light_direction: Sequence[float] | np.ndarray = DEFAULT_LIGHT,
    ambient: float = 0.35,
) -> np.ndarray:
    """Lambertian shading with one directional light plus ambient.

    ``rgb = albedo * (ambient + (1 - ambient) * max(0, n . l))``, ``l`` normalised here.

    Args:
        albedo: ``(n, 3)`` in ``[0, 1]``.
        normals: ``(n, 3)`` unit normals (camera frame, facing the camera).
        light_direction: ``(3,)`` direction towards the light, camera frame, any length > 0.
        ambient: in ``[0, 1]``.

    Returns:
        ``(n, 3)`` float64 in ``[0, 1]``.
    """
    light = np.asarray(light_direction, dtype=np.float64)
    norm = np.linalg.norm(light)
    if light.shape != (3,) or not np.isfinite(norm) or norm == 0:
        raise ValueError(f"light_direction must be a non-zero (3,) vector, got {light_direction!r}")
    if not 0.0 <= ambient <= 1.0:
        raise ValueError(f"ambient must be in [0, 1], got {ambient}")
    diffuse = np.clip(np.asarray(normals, dtype=np.float64) @ (light / norm), 0.0, None)
    shade = ambient + (1.0 - ambient) * diffuse
    return np.clip(np.asarray(albedo, dtype=np.float64) * shade[:, None], 0.0, 1.0)


def sample_texture(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear texture lookup with repeat wrapping, UV origin at the bottom left.

    Texel ``(r, c)`` of an ``h x w`` image (row 0 at the top, as PIL stores it) has its centre
    at ``uv = ((c + 0.5) / w, 1 - (r + 0.5) / h)`` (the OBJ / glTF / OpenGL convention), so
    ``x = u w - 0.5``, ``y = (1 - v) h - 0.5`` in texel units, interpolated between the four
    nearest centres, indices taken modulo the size.

    Args:
        image: ``(h, w, C)`` uint8 (scaled by 1/255) or float texture.
        uv: ``(n, 2)`` texture coordinates.

    Returns:
        ``(n, C)`` float64.
    """
    img = np.asarray(image)
    scale = 1.0 / 255.0 if img.dtype == np.uint8 else 1.0
    if img.ndim == 2:
        img = img[..., None]
    h, w = img.shape[:2]
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    x = uv[:, 0] * w - 0.5
    y = (1.0 - uv[:, 1]) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    c0, r0 = x0.astype(np.int64) % w, y0.astype(np.int64) % h
    c1, r1 = (c0 + 1) % w, (r0 + 1) % h
    top = img[r0, c0] * (1 - fx) + img[r0, c1] * fx
    bottom = img[r1, c0] * (1 - fx) + img[r1, c1] * fx
    return (top * (1 - fy) + bottom * fy) * scale


def _rgb(rgba) -> np.ndarray:
    """trimesh colours (uint8 RGBA, or float) -> float64 RGB in [0, 1]."""
    c = np.asarray(rgba)
    out = c[..., :3].astype(np.float64)
    return out / 255.0 if c.dtype.kind in "ui" else out


_TEXTURES: dict[int, tuple[object, np.ndarray]] = {}
"""Decoded texture arrays by ``id`` of their PIL image (the image is kept alive beside it, so
the id cannot be reused); decoding a large texture costs more than shading a view."""


def _texture_pixels(image) -> np.ndarray:
    if not hasattr(image, "convert"):
        return np.asarray(image)
    hit = _TEXTURES.get(id(image))
    if hit is None or hit[0] is not image:
        if len(_TEXTURES) >= 64:
            _TEXTURES.pop(next(iter(_TEXTURES)))
        hit = (image, np.asarray(image.convert("RGB")))
        _TEXTURES[id(image)] = hit
    return hit[1]


def _texture_albedo(visual, corners: np.ndarray, bary: np.ndarray) -> np.ndarray:
    material = getattr(visual, "material", None)
    image = getattr(material, "baseColorTexture", None)
    if image is None:
        image = getattr(material, "image", None)
    uv = getattr(visual, "uv", None)
    if image is None or uv is None or len(uv) == 0:
        main = getattr(material, "main_color", None)
        color = _rgb(main) if main is not None else np.full(3, GREY)
        return np.broadcast_to(color, (len(bary), 3)).copy()
    pixels = _texture_pixels(image)
    uv_hit = np.einsum("nk,nkc->nc", bary, np.asarray(uv, dtype=np.float64)[corners])
    albedo = sample_texture(pixels, uv_hit)[:, :3]
    if albedo.shape[1] == 1:
        albedo = np.repeat(albedo, 3, axis=1)
    factor = getattr(material, "baseColorFactor", None)
    if factor is not None:
        albedo = albedo * _rgb(factor)
    return albedo


def surface_albedo(
    mesh, faces: np.ndarray, barycentric: np.ndarray, color: np.ndarray | None = None
) -> np.ndarray:
    """Albedo at hits on ``mesh`` (precedence in the module docstring).

    Args:
        mesh: ``trimesh.Trimesh`` (its ``visual`` is read, never modified).
        faces: ``(n,)`` int face index of each hit.
        barycentric: ``(n, 3)`` weights of the face's vertices; clipped to ``>= 0`` and
            renormalised before interpolating colours (silhouette hits may lie one ulp outside).
        color: ``(3,)`` override in ``[0, 1]``, or None.

    Returns:
        ``(n, 3)`` float64 in ``[0, 1]``.
    """
    n = len(faces)
    if color is not None:
        c = np.asarray(color, dtype=np.float64).reshape(-1)[:3]
        return np.broadcast_to(c, (n, 3)).copy()
    bary = np.clip(np.asarray(barycentric, dtype=np.float64), 0.0, None)
    bary /= np.maximum(bary.sum(axis=1, keepdims=True), 1e-300)
    faces = np.asarray(faces, dtype=np.int64)
    corners = np.asarray(mesh.faces, dtype=np.int64)[faces]
    visual = mesh.visual
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        albedo = _texture_albedo(visual, corners, bary)
    elif kind == "vertex":
        albedo = np.einsum("nk,nkc->nc", bary, _rgb(visual.vertex_colors)[corners])
    elif kind == "face":
        albedo = _rgb(visual.face_colors)[faces]
    else:
        albedo = np.full((n, 3), GREY)
    return np.clip(albedo, 0.0, 1.0)
