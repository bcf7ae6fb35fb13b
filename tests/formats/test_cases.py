"""Case folders (mirascene.formats.cases): round trip, validation, atomic writes."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh
from PIL import Image

import mirascene.formats.cases as cases_mod
from mirascene.formats.cases import CaseData, find_cases, read_case, write_case
from mirascene.formats.glb import SceneObject
from mirascene.geometry import unproject_depth
from mirascene.geometry.types import PinholeCamera, Sim3

H, W = 24, 32


def _synthetic_case() -> CaseData:
    """Two boxes in front of a wall: a depth map, its PCM, masks, GT objects and a c2w."""
    camera = PinholeCamera.from_fov(np.deg2rad(60.0), W, H)
    depth = np.full((H, W), 5.0, np.float32)
    masks = np.zeros((2, H, W), bool)
    masks[0, 4:14, 3:12] = True
    masks[1, 10:20, 16:28] = True
    masks[0] &= ~masks[1]
    depth[masks[0]] = 2.0
    depth[masks[1]] = 3.0
    depth[0, :4] = 0.0  # a few invalid pixels
    valid = depth > 0
    pcm = unproject_depth(depth, camera.intrinsics).astype(np.float32)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    objects = []
    for k, extents in enumerate([(0.9, 0.5, 0.4), (0.6, 0.6, 0.9)]):
        mesh = trimesh.creation.box(extents=extents)
        mesh.visual.vertex_colors = [200, 50 * k, 30, 255]
        pose = Sim3(0.8 + k, np.eye(3), np.array([k - 0.5, 0.0, -2.5 - k]))
        objects.append(SceneObject(f"object_{k:03d}", mesh, pose))
    c2w = np.eye(4)
    c2w[:3, 3] = [0.0, 1.5, 4.0]
    return CaseData(image, masks, depth, pcm, valid, camera, objects, c2w, "gt")


@pytest.fixture
def case_dir(tmp_path):
    root = tmp_path / "cases" / "scn-0000001"
    write_case(root, _synthetic_case())
    return root


def test_round_trip(case_dir):
    case = _synthetic_case()
    back = read_case(case_dir)
    np.testing.assert_array_equal(back.image, case.image)
    np.testing.assert_array_equal(back.masks, case.masks)
    assert back.masks.dtype == bool and back.depth.dtype == np.float32
    np.testing.assert_array_equal(back.depth, case.depth)
    np.testing.assert_array_equal(back.pcm, case.pcm)  # NaN where the depth is invalid
    np.testing.assert_array_equal(back.valid, case.valid)
    np.testing.assert_array_equal(back.camera.intrinsics, case.camera.intrinsics)
    np.testing.assert_array_equal(back.c2w, case.c2w)
    assert back.depth_source == "gt"
    for got, want in zip(back.objects, case.objects):
        assert got.name == want.name
        np.testing.assert_allclose(got.mesh.vertices, want.mesh.vertices, atol=1e-6)
        np.testing.assert_allclose(got.pose.matrix, want.pose.matrix, atol=1e-12)
        np.testing.assert_array_equal(got.mesh.visual.vertex_colors, want.mesh.visual.vertex_colors)
    record = json.loads((case_dir / "gt" / "camera.json").read_text())
    assert set(record) == {"H", "W", "fov_x", "fov_y", "c2w"}
    assert np.isclose(record["fov_x"], np.deg2rad(60.0))
    assert float((case_dir / "depth/gt/fov_x_rad.txt").read_text()) == record["fov_x"]
    assert np.unique(np.asarray(Image.open(case_dir / "input/mask_000.png"))).tolist() == [0, 255]
    assert find_cases(case_dir.parent) == [case_dir]


def test_optional_parts_and_depth_source(case_dir):
    shutil.copytree(case_dir / "depth" / "gt", case_dir / "depth" / "moge")
    assert read_case(case_dir, depth_source="moge").depth_source == "moge"
    shutil.rmtree(case_dir / "depth" / "gt")
    assert read_case(case_dir).depth_source == "moge"  # the only one left
    with pytest.raises(ValueError, match="missing depth source"):
        read_case(case_dir, depth_source="gt")
    shutil.rmtree(case_dir / "depth")
    (case_dir / "gt" / "scene_camera.glb").unlink()
    case = read_case(case_dir)
    assert case.depth is None and case.pcm is None and case.valid is None
    assert case.depth_source is None and case.objects is None
    assert case.camera is not None  # from gt/camera.json
    np.testing.assert_allclose(case.camera.fov_x, np.deg2rad(60.0))
    shutil.rmtree(case_dir / "gt")
    case = read_case(case_dir)
    assert case.camera is None and case.c2w is None and case.num_objects == 2


def test_rgba_image_dropped_to_rgb(case_dir):
    rgb = np.asarray(Image.open(case_dir / "input/scene.png"))
    rgba = np.concatenate([rgb, np.full((H, W, 1), 77, np.uint8)], axis=2)
    Image.fromarray(rgba, "RGBA").save(case_dir / "input/scene.png")
    np.testing.assert_array_equal(read_case(case_dir).image, rgb)


def test_zero_one_masks_accepted(case_dir):
    mask = np.asarray(Image.open(case_dir / "input/mask_001.png")) // 255
    Image.fromarray(mask.astype(np.uint8)).save(case_dir / "input/mask_001.png")
    np.testing.assert_array_equal(read_case(case_dir).masks[1], mask > 0)


def _save_png(path, array):
    Image.fromarray(array).save(path)


BAD_INPUTS = {
    "missing image": (
        lambda d: (d / "input/scene.png").unlink(),
        r"scene\.png: missing",
    ),
    "corrupted image": (
        lambda d: (d / "input/scene.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage"),
        r"scene\.png: corrupted",
    ),
    "truncated mask": (
        lambda d: (d / "input/mask_001.png").write_bytes(
            (d / "input/mask_001.png").read_bytes()[:60]
        ),
        r"mask_001\.png: corrupted",
    ),
    "mask size": (
        lambda d: _save_png(d / "input/mask_001.png", np.zeros((H, W + 2), np.uint8)),
        r"mask_001\.png: mask is 34 x 24, image is 32 x 24",
    ),
    "non-binary mask": (
        lambda d: _save_png(
            d / "input/mask_000.png", np.arange(H * W, dtype=np.uint8).reshape(H, W) % 3 * 100
        ),
        r"mask_000\.png: mask is not binary",
    ),
    "colour mask": (
        lambda d: _save_png(d / "input/mask_000.png", np.tile(np.uint8([255, 0, 0]), (H, W, 1))),
        r"mask_000\.png: colour mask",
    ),
    "gap in masks": (
        lambda d: (d / "input/mask_001.png").rename(d / "input/mask_002.png"),
        r"input: masks are not numbered contiguously.*mask_001\.png",
    ),
    "no masks": (
        lambda d: [p.unlink() for p in (d / "input").glob("mask_*.png")],
        r"mask_000\.png: missing",
    ),
    "missing depth file": (
        lambda d: (d / "depth/gt/valid_mask.npy").unlink(),
        r"valid_mask\.npy: missing",
    ),
    "depth shape": (
        lambda d: np.save(d / "depth/gt/depth.npy", np.ones((H, W - 1), np.float32)),
        r"depth\.npy: shape \(24, 31\), expected \(24, 32\)",
    ),
    "pcm shape": (
        lambda d: np.save(d / "depth/gt/camera_pts_map.npy", np.ones((H, W), np.float32)),
        r"camera_pts_map\.npy: shape",
    ),
    "corrupted npy": (
        lambda d: (d / "depth/gt/depth.npy").write_bytes(b"not numpy"),
        r"depth\.npy: corrupted",
    ),
    "bad fov text": (
        lambda d: (d / "depth/gt/fov_x_rad.txt").write_text("wide"),
        r"fov_x_rad\.txt: expected one number",
    ),
    "bad intrinsics": (
        lambda d: np.save(d / "depth/gt/intrinsics.npy", np.zeros((3, 3))),
        r"intrinsics\.npy: intrinsics must be",
    ),
    "corrupted gt scene": (
        lambda d: (d / "gt/scene_camera.glb").write_bytes(b"glTF" + bytes(40)),
        r"scene_camera\.glb: not a readable glTF",
    ),
    "bad camera json": (
        lambda d: (d / "gt/camera.json").write_text('{"H": 24}'),
        r"camera\.json: not a camera record",
    ),
    "camera json size": (
        lambda d: (d / "gt/camera.json").write_text(
            json.dumps({"H": 10, "W": 10, "fov_x": 1.0, "fov_y": 1.0})
        ),
        r"camera\.json: camera is 10 x 10, image is 32 x 24",
    ),
}


@pytest.mark.parametrize("name", list(BAD_INPUTS))
def test_bad_input_names_the_file(case_dir, name):
    damage, message = BAD_INPUTS[name]
    damage(case_dir)
    with pytest.raises(ValueError, match=message):
        read_case(case_dir)


def test_gt_object_count_must_match_masks(case_dir):
    Image.fromarray(np.zeros((H, W), np.uint8)).save(case_dir / "input/mask_002.png")
    with pytest.raises(ValueError, match=r"scene_camera\.glb: 2 objects but 3 masks"):
        read_case(case_dir)


def test_several_depth_sources_need_a_choice(case_dir):
    (case_dir / "depth/gt").rename(case_dir / "depth/a")
    shutil.copytree(case_dir / "depth/a", case_dir / "depth/b")
    with pytest.raises(ValueError, match="several depth sources"):
        read_case(case_dir)
    assert read_case(case_dir, depth_source="b").depth_source == "b"


def test_interrupted_write_leaves_nothing_readable(tmp_path, monkeypatch):
    real = cases_mod.write_text_atomic

    def failing(path, text):
        if path.name == "camera.json":  # the last file of the case
            raise KeyboardInterrupt("simulated interruption")
        real(path, text)

    monkeypatch.setattr(cases_mod, "write_text_atomic", failing)
    root = tmp_path / "cases" / "scn-0000002"
    with pytest.raises(KeyboardInterrupt):
        write_case(root, _synthetic_case())
    assert not root.exists()
    assert list((tmp_path / "cases").iterdir()) == []  # the temporary folder is gone too
    with pytest.raises(ValueError, match="no such case folder"):
        read_case(root)
    assert find_cases(tmp_path / "cases") == []


def test_interrupted_overwrite_keeps_the_old_case(case_dir, monkeypatch):
    def failing(path, text):
        raise OSError("disk full")

    monkeypatch.setattr(cases_mod, "write_text_atomic", failing)
    with pytest.raises(OSError, match="disk full"):
        write_case(case_dir, _synthetic_case())
    assert read_case(case_dir).num_objects == 2
    assert [p.name for p in case_dir.parent.iterdir()] == [case_dir.name]


def test_overwrite_rules(tmp_path, case_dir):
    write_case(case_dir, _synthetic_case())  # replacing a case is fine
    with pytest.raises(FileExistsError):
        write_case(case_dir, _synthetic_case(), overwrite=False)
    other = tmp_path / "not_a_case"
    other.mkdir()
    (other / "precious.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not a case folder"):
        write_case(other, _synthetic_case())
    assert (other / "precious.txt").read_text() == "keep me"


def test_case_data_validation():
    case = _synthetic_case()
    with pytest.raises(ValueError, match="masks must be"):
        CaseData(case.image, case.masks[:, :-1], None, None, None, None)
    with pytest.raises(ValueError, match="given together"):
        CaseData(case.image, case.masks, case.depth, None, None, case.camera)
    with pytest.raises(ValueError, match="GT objects"):
        CaseData(case.image, case.masks, None, None, None, None, case.objects[:1])
