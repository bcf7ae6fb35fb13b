"""Albedo lookup (override, texture, vertex and face colours, grey) and Lambert shading."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image
from render_scenes import small_camera

from mirascene.assets.types import PosedObject
from mirascene.geometry.types import Sim3
from mirascene.render import GREY, lambert, render, sample_texture, surface_albedo

QUADRANTS = {  # texture quadrant (image rows top-down) -> colour
    "top_left": (1.0, 0.0, 0.0),
    "top_right": (0.0, 1.0, 0.0),
    "bottom_left": (0.0, 0.0, 1.0),
    "bottom_right": (1.0, 1.0, 0.0),
}


def quadrant_texture(size: int = 16) -> Image.Image:
    img = np.zeros((size, size, 3), dtype=np.uint8)
    h = size // 2
    img[:h, :h] = np.multiply(QUADRANTS["top_left"], 255)
    img[:h, h:] = np.multiply(QUADRANTS["top_right"], 255)
    img[h:, :h] = np.multiply(QUADRANTS["bottom_left"], 255)
    img[h:, h:] = np.multiply(QUADRANTS["bottom_right"], 255)
    return Image.fromarray(img)


def textured_card(z: float = -2.0, half: float = 0.5, material=None) -> trimesh.Trimesh:
    """A square facing the camera with uv (0, 0) at its bottom-left corner, (1, 1) top-right."""
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    mesh = trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)
    mat = material or trimesh.visual.material.SimpleMaterial(image=quadrant_texture())
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, material=mat)
    return mesh


def card_pixels(res) -> dict[str, tuple[int, int]]:
    """One pixel well inside each quadrant of the card's image."""
    rows, cols = np.nonzero(res.masks[0])
    r0, r1, c0, c1 = rows.min(), rows.max(), cols.min(), cols.max()
    qr, qc = (r1 - r0) // 4, (c1 - c0) // 4
    return {
        "top_left": (r0 + qr, c0 + qc),
        "top_right": (r0 + qr, c1 - qc),
        "bottom_left": (r1 - qr, c0 + qc),
        "bottom_right": (r1 - qr, c1 - qc),
    }


def test_texture_quadrants_land_on_the_right_image_quadrants():
    """(g) uv origin bottom-left: the texture's top-left quadrant shows at the card's top-left."""
    cam = small_camera()
    res = render([PosedObject(textured_card(), Sim3.identity())], cam, ambient=1.0)
    for name, (i, j) in card_pixels(res).items():
        np.testing.assert_allclose(res.rgb[i, j], QUADRANTS[name], atol=1e-6, err_msg=name)


def test_pbr_texture_is_multiplied_by_the_base_colour_factor():
    mat = trimesh.visual.material.PBRMaterial(
        baseColorTexture=quadrant_texture(), baseColorFactor=[255, 255, 255, 255]
    )
    mat.baseColorFactor = np.array([128, 255, 255, 255], dtype=np.uint8)
    cam = small_camera()
    res = render([PosedObject(textured_card(material=mat), Sim3.identity())], cam, ambient=1.0)
    i, j = card_pixels(res)["top_left"]
    np.testing.assert_allclose(res.rgb[i, j], [128 / 255, 0, 0], atol=1e-6)


def test_sample_texture_bilinear_wraps_with_texel_centres():
    img = np.array([[[0.0], [1.0]], [[2.0], [3.0]]])  # rows top-down
    centres = np.array([[0.25, 0.75], [0.75, 0.75], [0.25, 0.25], [0.75, 0.25]])
    np.testing.assert_allclose(sample_texture(img, centres)[:, 0], [0, 1, 2, 3])
    np.testing.assert_allclose(sample_texture(img, [[0.5, 0.5]])[:, 0], [1.5])
    np.testing.assert_allclose(sample_texture(img, [[1.25, -0.75]])[:, 0], [2.0])  # repeat
    u8 = np.full((2, 2, 3), 255, dtype=np.uint8)
    np.testing.assert_allclose(sample_texture(u8, [[0.3, 0.6]]), [[1.0, 1.0, 1.0]])


def test_vertex_colours_interpolate_barycentrically():
    """(g) a red-green-blue triangle: each pixel shows the barycentric mix of its hit point."""
    v = np.array([[-1.0, -0.8, -2.0], [1.0, -0.8, -2.0], [0.0, 0.9, -2.0]])
    colors = np.array([[255, 0, 0, 255], [0, 255, 0, 255], [0, 0, 255, 255]], dtype=np.uint8)
    tri = trimesh.Trimesh(v, [[0, 1, 2]], vertex_colors=colors, process=False)
    cam = small_camera()
    res = render([PosedObject(tri, Sim3.identity())], cam, ambient=1.0)
    mask = res.masks[0]
    p = res.pcm[mask][:, :2]
    a, b, c = v[:, :2]
    m = np.stack([b - a, c - a], axis=1)
    b12 = np.linalg.solve(m, (p - a).T).T
    expected = np.stack([1 - b12.sum(1), b12[:, 0], b12[:, 1]], axis=1)
    np.testing.assert_allclose(res.rgb[mask], expected, atol=1e-5)
    assert mask.sum() > 500


def test_face_colours_override_and_default_grey():
    box = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    faces = np.asarray(box.faces)
    bary = np.full((len(faces), 3), 1 / 3)
    ids = np.arange(len(faces))
    np.testing.assert_allclose(surface_albedo(box, ids, bary), GREY)
    red = box.copy()
    red.visual.face_colors = [255, 0, 0, 255]
    np.testing.assert_allclose(surface_albedo(red, ids, bary), np.tile([1.0, 0, 0], (12, 1)))
    override = surface_albedo(red, ids, bary, np.array([0, 0.5, 1]))
    np.testing.assert_allclose(override, np.tile([0, 0.5, 1], (12, 1)))


def test_lambert_terms():
    albedo = np.array([[0.8, 0.4, 0.2]] * 3)
    normals = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 0, -1.0]])
    out = lambert(albedo, normals, light_direction=(0, 0, 5), ambient=0.25)
    np.testing.assert_allclose(out, albedo * np.array([1.0, 0.25, 0.25])[:, None])
    with pytest.raises(ValueError):
        lambert(albedo, normals, light_direction=(0, 0, 0))
    with pytest.raises(ValueError):
        lambert(albedo, normals, ambient=1.5)


def test_environment_is_shaded_and_objects_tilted_away_are_darker():
    cam = small_camera()
    floor = trimesh.Trimesh(
        np.array([[-9, -1, 0], [9, -1, 0], [9, -1, -9], [-9, -1, -9.0]]),
        [[0, 1, 2], [0, 2, 3]],
        vertex_colors=np.tile([0, 255, 0, 255], (4, 1)).astype(np.uint8),
        process=False,
    )
    res = render([], cam, environment=[PosedObject(floor, Sim3.identity())], ambient=0.5)
    bottom = res.rgb[-1, 64]
    assert bottom[1] > 0.5 and bottom[0] == bottom[2] == 0  # green, lit from above
    card = PosedObject(textured_card(), Sim3.identity(), color=np.array([1.0, 1.0, 1.0]))
    facing = render([card], cam, light_direction=(0, 0, 1)).rgb[48, 64]
    grazing = render([card], cam, light_direction=(1, 0, 0.2)).rgb[48, 64]
    np.testing.assert_allclose(facing, 1.0, atol=1e-6)
    assert (grazing < facing).all()
