"""Bad inputs give one-line errors naming the file: oversized images, camera records with the
wrong types, case folders validated like ``--depth`` files, ground truth read only when needed.
"""

from __future__ import annotations

import json
import struct
import zlib

import numpy as np
import pytest
import trimesh
from PIL import Image

import mirascene.cli.reconstruct as reconstruct_command
from mirascene.cli import main
from mirascene.depth import load_case_depth, load_depth
from mirascene.formats.cases import CaseData, read_case, write_case
from mirascene.formats.glb import SceneObject
from mirascene.formats.images import MAX_IMAGE_SIDE, read_image, read_mask
from mirascene.geometry import unproject_depth
from mirascene.geometry.types import PinholeCamera, Sim3

H, W = 24, 32


def _png_header(width: int, height: int, bit_depth: int = 8, colour: int = 0) -> bytes:
    """A PNG that declares ``width x height`` and holds no pixel data (PIL reads the header on
    open, so the size checks run without a 15000 x 15000 image in memory)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b""))
        + chunk(b"IEND", b"")
    )


@pytest.mark.parametrize("size", [(15000, 15000), (MAX_IMAGE_SIDE + 1, 16), (16, 9000)])
def test_oversized_images_are_refused_before_decoding(tmp_path, size):
    path = tmp_path / "big.png"
    path.write_bytes(_png_header(*size))
    limit = rf"big\.png: image .*images are limited to {MAX_IMAGE_SIDE} x {MAX_IMAGE_SIDE}"
    with pytest.raises(ValueError, match=limit):
        read_image(path)
    with pytest.raises(ValueError, match=limit):
        read_mask(path)
    path.write_bytes(_png_header(*size, bit_depth=16))
    with pytest.raises(ValueError, match=limit):
        load_depth(path, fov_deg=60)


def test_the_size_limit_itself_is_accepted(tmp_path):
    Image.fromarray(np.zeros((2, MAX_IMAGE_SIDE, 3), np.uint8)).save(tmp_path / "wide.png")
    assert read_image(tmp_path / "wide.png").shape == (2, MAX_IMAGE_SIDE, 3)


def test_oversized_image_is_one_line_on_the_command_line(tmp_path, capsys):
    (tmp_path / "big.png").write_bytes(_png_header(15000, 15000, colour=2))
    argv = ["reconstruct", "--image", str(tmp_path / "big.png"), "--masks", "m.png"]
    assert main([*argv, "--depth", "d.npy", "--fov", "60", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "big.png: image too large" in err


def _case() -> CaseData:
    camera = PinholeCamera.from_fov(np.deg2rad(60.0), W, H)
    depth = np.full((H, W), 5.0, np.float32)
    masks = np.zeros((2, H, W), bool)
    masks[0, 4:14, 3:12] = True
    masks[1, 10:20, 16:28] = True
    depth[masks[0]], depth[masks[1]] = 2.0, 3.0
    pcm = unproject_depth(depth, camera.intrinsics).astype(np.float32)
    image = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    objects = [
        SceneObject(f"object_{k:03d}", trimesh.creation.box(extents=(0.5, 0.5, 0.5)), pose)
        for k, pose in enumerate([Sim3(1.0, np.eye(3), np.array([k, 0.0, -2.5])) for k in (0, 1)])
    ]
    return CaseData(image, masks, depth, pcm, depth > 0, camera, objects, np.eye(4), "gt")


@pytest.fixture
def case_dir(tmp_path):
    root = tmp_path / "case"
    write_case(root, _case())
    return root


CAMERA_RECORDS = {
    "string width": ({"H": 24, "W": "32", "fov_x": 1.0, "fov_y": 0.8}, r"W must be an integer"),
    "null height": ({"H": None, "W": 32, "fov_x": 1.0, "fov_y": 0.8}, r"H must be an integer"),
    "fractional": ({"H": 24.5, "W": 32, "fov_x": 1.0, "fov_y": 0.8}, r"H must be an integer"),
    "boolean": ({"H": 24, "W": 32, "fov_x": True, "fov_y": 0.8}, r"fov_x must be a finite"),
    "string fov": ({"H": 24, "W": 32, "fov_x": "wide", "fov_y": 0.8}, r"fov_x must be a finite"),
    "list fov": ({"H": 24, "W": 32, "fov_x": 1.0, "fov_y": [1]}, r"fov_y must be a finite"),
    "null record": (None, r"not a camera record .*got NoneType"),
    "list record": ([24, 32], r"not a camera record"),
    "string c2w": ({"H": 24, "W": 32, "fov_x": 1.0, "fov_y": 0.8, "c2w": "eye"}, r"c2w must be"),
}


@pytest.mark.parametrize("name", list(CAMERA_RECORDS))
def test_camera_record_with_wrong_types_names_the_file_and_key(case_dir, name):
    record, message = CAMERA_RECORDS[name]
    (case_dir / "gt/camera.json").write_text(json.dumps(record))
    with pytest.raises(ValueError, match=r"camera\.json: " + message):
        read_case(case_dir)
    (case_dir / "gt/camera.json").write_text('{"H": 1e400, "W": 32, "fov_x": 1, "fov_y": 1}')
    with pytest.raises(ValueError, match=r"camera\.json: H must be an integer, got inf"):
        read_case(case_dir)


def test_corrupt_ground_truth_does_not_block_a_model_only_read(case_dir):
    (case_dir / "gt/scene_camera.glb").write_bytes(b"glTF" + bytes(40))
    (case_dir / "gt/camera.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"scene_camera\.glb|camera\.json"):
        read_case(case_dir)  # ground truth asked for: its errors stand
    case = read_case(case_dir, gt=False)
    assert case.objects is None and case.c2w is None and case.camera is not None
    assert load_case_depth(case_dir).valid.all()


def _run_case(monkeypatch, capsys, case_dir, tmp_path, *extra) -> tuple[int, str, list]:
    """``mira-scene reconstruct CASE`` with the model and the pipeline stubbed out: what the
    command reads and checks before the model runs."""
    scenes = []
    monkeypatch.setattr(reconstruct_command, "build_predictor", lambda *a: object())

    def fake_reconstruct(args, scene, case, dest, predictor=None, segmenter=None):
        scenes.append(scene)
        return {"objects": []}

    monkeypatch.setattr(reconstruct_command, "reconstruct", fake_reconstruct)
    rc = main(["reconstruct", str(case_dir), "--out", str(tmp_path / "out"), *extra])
    return rc, capsys.readouterr().err, scenes


def test_model_only_run_ignores_a_corrupt_gt_scene(monkeypatch, capsys, case_dir, tmp_path):
    (case_dir / "gt/scene_camera.glb").write_bytes(b"glTF" + bytes(40))
    rc, err, scenes = _run_case(monkeypatch, capsys, case_dir, tmp_path)
    assert rc == 0 and err == "" and len(scenes) == 1
    rc, err, _ = _run_case(monkeypatch, capsys, case_dir, tmp_path, "--oracle")
    assert rc == 1 and "scene_camera.glb: not a readable glTF" in err


@pytest.mark.parametrize("damage", ["all-false valid_mask", "NaN depth marked valid"])
def test_case_depth_is_checked_like_a_depth_file(monkeypatch, capsys, case_dir, tmp_path, damage):
    folder = case_dir / "depth/gt"
    if damage == "all-false valid_mask":
        np.save(folder / "valid_mask.npy", np.zeros((H, W), bool))
    else:
        np.save(folder / "depth.npy", np.full((H, W), np.nan, np.float32))
    rc, err, scenes = _run_case(monkeypatch, capsys, case_dir, tmp_path)
    assert rc == 1 and not scenes
    assert err.count("\n") == 1 and "depth/gt/depth.npy: no valid depth" in err
    # the same error as the depth given as a file
    np.save(tmp_path / "d.npy", np.full((H, W), np.nan, np.float32))
    with pytest.raises(ValueError, match=r"d\.npy: no valid depth"):
        load_depth(tmp_path / "d.npy", fov_deg=60)


def test_case_nan_depth_marked_valid_is_made_invalid(case_dir):
    folder = case_dir / "depth/gt"
    depth = np.load(folder / "depth.npy")
    depth[0, :3] = np.nan
    depth[1, 0] = np.inf
    depth[2, 0] = 65.535  # far beyond a 5 m deep room
    np.save(folder / "depth.npy", depth)
    assert np.load(folder / "valid_mask.npy").all()
    dm = load_case_depth(case_dir)
    assert dm.valid.sum() == H * W - 5 and dm.far_pixels == 1
    assert np.isfinite(dm.depth).all() and np.isfinite(dm.pcm).all()
    assert not read_case(case_dir).valid[0, :3].any()
