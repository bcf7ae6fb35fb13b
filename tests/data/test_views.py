"""Occlusion of the data engine's case folders: a hand-made scene of two boxes, the back one
half hidden behind the front one, against its hand-computed occlusion rates."""

from __future__ import annotations

import numpy as np
import trimesh

from mirascene.assets.types import Asset, PosedObject
from mirascene.data.generate import view_case
from mirascene.data.views import View, occlusion_rates
from mirascene.formats.cases import read_case, write_case
from mirascene.geometry.types import PinholeCamera, Sim3
from mirascene.render import render

W = H = 64


def two_boxes() -> View:
    """Camera: 90 deg, 64 px, so ``f = 32``, ``c = 32``. Back box: the unit cube at depth 4
    (front face at ``d = 3.5``, half side ``32 * 0.5 / 3.5 = 4.57`` px: columns and rows 27 ..
    36, 100 pixels). Front box: side 2 over ``x in [0, 2]``, ``y in [-1, 1]``, ``z in [-3, -1]``;
    its left face lies on the plane ``x = 0`` through the camera, which projects onto the line
    ``u = c``: it covers every column ``j >= 32`` of every row, hiding exactly the right half of
    the back box (columns 32 .. 36). So the back box's occlusion is ``1 - 50 / 100 = 0.5`` and
    the front box's is 0 (it covers ``32 x 64`` pixels, all visible)."""
    camera = PinholeCamera.from_fov(np.pi / 2, W, H)
    cube = trimesh.creation.box((1.0, 1.0, 1.0))
    assets = tuple(Asset(f"test/box{k}", "box", "test", "CC0", cube.copy()) for k in range(2))
    poses = (Sim3(2.0, np.eye(3), [1.0, 0.0, -2.0]), Sim3(1.0, np.eye(3), [0.0, 0.0, -4.0]))
    result = render([PosedObject(a.mesh, p) for a, p in zip(assets, poses)], camera)
    return View(result, camera, assets, poses, Sim3.identity(), "two-boxes")


def test_occlusion_of_two_boxes_one_half_behind_the_other(tmp_path):
    view = two_boxes()
    res = view.result
    # the hand-computed masks
    back = np.zeros((H, W), bool)
    back[27:37, 27:37] = True
    front = np.zeros((H, W), bool)
    front[:, 32:] = True
    np.testing.assert_array_equal(res.amodal[1], back)
    np.testing.assert_array_equal(res.masks[1], back & ~front)
    np.testing.assert_array_equal(res.masks[0], front)
    np.testing.assert_allclose(occlusion_rates(res.masks, res.amodal), [0.0, 0.5], atol=1e-12)

    # recorded in the case folder's gt/occlusion.json and read back
    write_case(tmp_path / "case", view_case(view))
    assert (tmp_path / "case" / "gt" / "occlusion.json").is_file()
    assert read_case(tmp_path / "case").occlusion == (0.0, 0.5)
    assert read_case(tmp_path / "case", gt=False).occlusion is None  # ground truth only

    # an older case without the file reads, with no occlusion
    (tmp_path / "case" / "gt" / "occlusion.json").unlink()
    assert read_case(tmp_path / "case").occlusion is None


def test_occlusion_rates_of_empty_and_full_masks():
    visible = np.zeros((3, 4, 4), bool)
    amodal = np.zeros((3, 4, 4), bool)
    amodal[1, :2] = True  # 8 amodal pixels, none visible
    amodal[2] = visible[2] = True  # all 16 visible
    visible[1, 0, :2] = True  # 2 of 8 visible
    np.testing.assert_allclose(occlusion_rates(visible, amodal), [0.0, 0.75, 0.0])
