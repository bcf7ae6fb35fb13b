"""Contact sheets and colour maps (mirascene.data.preview)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image

import mirascene.data.preview as preview_mod
from mirascene.data.preview import (
    PANELS,
    VIRIDIS_ANCHORS,
    PreviewRow,
    ccm_from_pcm,
    contact_sheet,
    sheet_size,
)
from mirascene.formats.cases import CaseData
from mirascene.formats.glb import SceneObject
from mirascene.geometry import unproject_depth
from mirascene.geometry.types import PinholeCamera, Sim3
from mirascene.vis.colors import ccm_overlay, ccm_to_rgb, depth_to_rgb, masks_to_rgb

LUMA = np.array([0.2126, 0.7152, 0.0722])


def _case(h: int = 20, w: int = 30, seed: int = 0) -> CaseData:
    rng = np.random.default_rng(seed)
    camera = PinholeCamera.from_fov(1.0, w, h)
    depth = np.full((h, w), 4.0, np.float32)
    masks = np.zeros((2, h, w), bool)
    masks[0, 2:10, 2:12] = True
    masks[1, 8:18, 14:26] = True
    masks[0] &= ~masks[1]
    depth[masks[0]], depth[masks[1]] = 2.0, 3.0
    pcm = unproject_depth(depth, camera.intrinsics).astype(np.float32)
    objects = [
        SceneObject(f"object_{k:03d}", trimesh.creation.box(), Sim3(2.0, np.eye(3), [0, 0, -3.0]))
        for k in range(2)
    ]
    image = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    return CaseData(image, masks, depth, pcm, depth > 0, camera, objects)


@pytest.mark.parametrize(("n", "columns", "tile"), [(1, PANELS, 64), (3, ("image", "ccm"), 48)])
def test_sheet_pixel_size(tmp_path, n, columns, tile):
    path = tmp_path / "sheet.png"
    items = [_case(seed=i) for i in range(n)]
    sheet = contact_sheet(items, path, columns=columns, tile=tile)
    width, height = sheet_size(n, len(columns), tile)
    assert (width, height) == (
        preview_mod.PAD + len(columns) * (tile + preview_mod.PAD),
        preview_mod.PAD + n * (preview_mod.CAPTION + tile + preview_mod.PAD),
    )
    assert sheet.shape == (height, width, 3) and sheet.dtype == np.uint8
    with Image.open(path) as img:
        assert img.size == (width, height) and img.mode == "RGB"
    assert [p.name for p in tmp_path.iterdir()] == ["sheet.png"]  # no temporary left


def test_sheet_accepts_predicted_ccms_samples_and_rows(tmp_path):
    case = _case()
    k, h, w = case.masks.shape
    ccm = np.random.default_rng(1).uniform(-0.5, 0.5, (k, h, w, 3))
    sample_like = type(
        "Sample",
        (),
        {
            "image": case.image,
            "mask": case.masks[0],
            "crop_image": case.image[:16, :16],
            "crop_ccm": ccm[0, :16, :16].astype(np.float32),
            "crop_ccm_valid": case.masks[0, :16, :16],
            "crop_pcm": case.pcm[:16, :16],
            "asset": "procedural/box/000001",
        },
    )()
    row = PreviewRow(case.image, case.masks, label="bare")  # no depth, no CCM
    sheet = contact_sheet([(case, ccm, case.masks), sample_like, row], tmp_path / "s.png", tile=40)
    assert sheet.shape[:2] == sheet_size(3, len(PANELS), 40)[::-1]
    with pytest.raises(ValueError, match="nothing"):
        contact_sheet([], tmp_path / "e.png")
    with pytest.raises(ValueError, match="columns"):
        contact_sheet([case], tmp_path / "e.png", columns=("normals",))


def test_ccm_to_rgb_end_points_and_background():
    ccm = np.array([[[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5], [0.0, 0.25, -0.7], [0.1, 0.1, 0.1]]])
    valid = np.array([[True, True, True, False]])
    rgb = ccm_to_rgb(ccm, valid, background=(9, 8, 7))
    assert rgb.dtype == np.uint8
    np.testing.assert_array_equal(rgb[0, 0], [0, 0, 0])
    np.testing.assert_array_equal(rgb[0, 1], [255, 255, 255])
    np.testing.assert_array_equal(rgb[0, 2], [128, 191, 0])  # clipped below -0.5
    np.testing.assert_array_equal(rgb[0, 3], [9, 8, 7])
    nan = ccm_to_rgb(np.full((1, 3), np.nan), background=(1, 2, 3))
    np.testing.assert_array_equal(nan, [[1, 2, 3]])


def test_depth_to_rgb_is_monotone_and_injective_on_a_ramp():
    assert (np.diff(VIRIDIS_ANCHORS @ LUMA) > 0).all()
    depth = np.linspace(1.0, 10.0, 128)[None]
    rgb = depth_to_rgb(depth, near=1.0, far=10.0)[0]
    luma = rgb.astype(np.float64) @ LUMA
    assert (np.diff(luma) < 0).all()  # nearer is brighter
    assert len({tuple(c) for c in rgb}) == 128
    np.testing.assert_array_equal(rgb[0], VIRIDIS_ANCHORS[-1])
    np.testing.assert_array_equal(rgb[-1], VIRIDIS_ANCHORS[0])


def test_depth_to_rgb_background_and_default_range():
    depth = np.array([[1.0, 2.0, 0.0, np.nan, 3.0]])
    rgb = depth_to_rgb(depth, background=(5, 5, 5))
    np.testing.assert_array_equal(rgb[0, 2], [5, 5, 5])
    np.testing.assert_array_equal(rgb[0, 3], [5, 5, 5])
    luma = rgb[0, [0, 1, 4]].astype(np.float64) @ LUMA
    assert luma[0] > luma[1] > luma[2]
    rgb = depth_to_rgb(depth, valid=np.array([[True, False, True, True, True]]))
    np.testing.assert_array_equal(rgb[0, 1], [0, 0, 0])


def test_gt_ccm_from_pcm_inverts_the_pose():
    case = _case()
    ccm, valid = ccm_from_pcm(case.pcm, case.masks, case.valid, [o.pose for o in case.objects])
    np.testing.assert_array_equal(valid, case.masks)
    pose = case.objects[1].pose
    np.testing.assert_allclose(pose.apply(ccm[1][valid[1]]), case.pcm[valid[1]], atol=1e-5)
    overlay = ccm_overlay(case.image, ccm, valid)
    np.testing.assert_array_equal(overlay[valid[1]], ccm_to_rgb(ccm[1][valid[1]]))
    coloured = masks_to_rgb(case.image, case.masks)
    assert coloured.shape == case.image.shape and coloured.dtype == np.uint8
