"""``mira-scene reconstruct --image ... --masks ... --depth ...``: the predictor and depth model
wiring (stubbed: the model modules are not needed here) and every bad input of the issue, each
with an error that names the file, or a failure status for that object alone."""

import json
import sys
import types

import numpy as np
import pytest
import torch
from PIL import Image

from mirascene.cli import main


def _args(files, *extra, masks=None):
    n = len(list(files.glob("mask_*.png")))
    masks = masks or [str(files / f"mask_{k:03d}.png") for k in range(n)]
    return [
        "reconstruct",
        "--image",
        str(files / "scene.png"),
        "--masks",
        *masks,
        "--depth",
        str(files / "depth.npy"),
        "--intrinsics",
        str(files / "K.npy"),
        "--ccm-resolution",
        "64",
        "--out",
        str(files / "out"),
        *extra,
    ]


def _statuses(files):
    poses = json.loads((files / "out" / "poses.json").read_text())
    return [p["status"] for p in poses.values()]


def test_image_path_runs_the_model_and_caches(files, model):
    assert main(_args(files)) == 0
    auto = "cuda" if torch.cuda.is_available() else "cpu"  # --device auto
    tau = {"layout_temperature": None}
    assert model == [{"checkpoint": None, "seed": 0, "steps": None, **tau, "device": auto}]
    assert set(_statuses(files)) == {"ok"} and (files / "out" / "scene.glb").is_file()
    assert main(_args(files, "--checkpoint", "ckpt", "--seed", "5", "--steps", "3")) == 0
    assert model[-1] == {"checkpoint": "ckpt", "seed": 5, "steps": 3, **tau, "device": auto}
    assert main(_args(files, "--layout-temperature", "0")) == 0
    assert model[-1]["layout_temperature"] == 0.0
    report = json.loads((files / "out" / "report.json").read_text())
    assert all(not r["computed"] for r in report["stages"].values())  # the stub's fingerprint


def test_depth_model_is_wired(files, model, source, monkeypatch):
    calls = []

    def estimate_depth(kind, weights, image, fov_deg=None, intrinsics=None):
        calls.append((kind, weights, image.shape, fov_deg, intrinsics))
        return source[2]

    stub = types.ModuleType("mirascene.depth.monocular")
    stub.estimate_depth = estimate_depth
    monkeypatch.setitem(sys.modules, "mirascene.depth.monocular", stub)
    args = _args(files, "--depth-model", "moge", "--depth-weights", "W", "--fov", "50")
    args = [a for a in args if a not in ("--depth", str(files / "depth.npy"))]
    args = [a for a in args if a not in ("--intrinsics", str(files / "K.npy"))]
    assert main(args) == 0
    assert calls == [("moge", "W", source[1].image.shape, 50.0, None)]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--depth-model", "moge", "--depth-weights", "W"], "not both"),
        (["--depth-model", "depth-anything"], "needs --depth-weights"),
        (["--depth-weights", "W"], "goes with --depth-model"),
        (["--oracle"], "--oracle needs a case folder"),
        (["somecase"], "not both"),
    ],
)
def test_argument_errors(files, model, capsys, extra, message):
    assert main(_args(files, *extra)) == 1
    assert message in capsys.readouterr().err
    assert not (files / "out").exists()


def _fails_with(files, capsys, name, masks=None):
    assert main(_args(files, masks=masks)) == 1
    err = capsys.readouterr().err
    assert str(files / name) in err, err
    assert not (files / "out").exists()
    return err


def test_mask_size_differs_from_the_image(files, model, capsys):
    Image.fromarray(np.zeros((8, 8), np.uint8)).save(files / "mask_001.png")
    assert "image is" in _fails_with(files, capsys, "mask_001.png")


def test_non_binary_mask(files, model, capsys):
    mask = np.asarray(Image.open(files / "mask_000.png")).copy()
    mask[:2, :2] = 128
    Image.fromarray(mask).save(files / "mask_000.png")
    assert "not binary" in _fails_with(files, capsys, "mask_000.png")


def test_binary_masks_of_other_values_and_grey_rgb_are_fine(files, model):
    mask = np.asarray(Image.open(files / "mask_000.png")) > 0
    Image.fromarray(mask.astype(np.uint8)).save(files / "mask_000.png")  # 0/1
    Image.fromarray(np.repeat(mask[..., None] * 200, 3, 2).astype(np.uint8)).save(
        files / "mask_001.png"
    )  # 0/200 as equal RGB channels
    assert main(_args(files)) == 0
    assert set(_statuses(files)) == {"ok"}


@pytest.mark.parametrize("name", ["scene.png", "mask_001.png"])
def test_corrupted_png(files, model, capsys, name):
    (files / name).write_bytes(np.random.default_rng(0).bytes(300))
    assert "corrupted" in _fails_with(files, capsys, name)


def test_missing_file(files, model, capsys):
    masks = [str(files / "mask_000.png"), str(files / "nope.png")]
    assert "no such file" in _fails_with(files, capsys, "nope.png", masks=masks)


def test_all_nan_depth(files, model, capsys):
    np.save(files / "depth.npy", np.full(np.load(files / "depth.npy").shape, np.nan, np.float32))
    assert "no valid depth" in _fails_with(files, capsys, "depth.npy")


def test_an_empty_mask_fails_alone(files, model, capsys):
    Image.fromarray(np.zeros((128, 128), np.uint8)).save(files / "mask_001.png")
    assert main(_args(files)) == 0  # the scene is written; failures are listed on stderr
    assert "object 001 failed" in capsys.readouterr().err
    statuses = _statuses(files)
    assert statuses[1] == "failed" and all(s == "ok" for k, s in enumerate(statuses) if k != 1)
    assert (files / "out" / "scene.glb").is_file() and (files / "out" / "objects/000.glb").is_file()


def test_a_mask_of_a_few_pixels_fails_alone(files, model, capsys):
    mask = np.asarray(Image.open(files / "mask_001.png")) > 0
    rows, cols = np.nonzero(mask)
    few = np.zeros_like(mask)
    few[rows[:3], cols[:3]] = True
    Image.fromarray(few.astype(np.uint8) * 255).save(files / "mask_001.png")
    assert main(_args(files)) == 0
    assert "object 001 insufficient" in capsys.readouterr().err
    statuses = _statuses(files)
    assert statuses[1] == "insufficient" and statuses.count("ok") == len(statuses) - 1


def test_a_mask_over_invalid_depth_fails_alone(files, model, capsys):
    mask = np.asarray(Image.open(files / "mask_001.png")) > 0
    depth = np.load(files / "depth.npy")
    np.save(files / "depth.npy", np.where(mask, np.nan, depth))
    assert main(_args(files)) == 0
    report = json.loads((files / "out" / "report.json").read_text())
    assert report["objects"][1]["status"] == "insufficient"
    assert report["objects"][1]["correspondences"] == 0
    assert [o["status"] for o in report["objects"]].count("ok") == len(report["objects"]) - 1
