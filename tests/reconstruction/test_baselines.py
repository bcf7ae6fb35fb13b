"""The Raw-pose and Coord-Cube baselines through the reconstruction pipeline: the predictor's
pose is the layout sample decoded independently (quaternion algebra for Raw, an SVD Umeyama
for Coord Cube), the layout stream sees the crop's point map of the input depth, and the align
stage takes the decoded pose as the fit, also when it is read back from the stage cache."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from test_predict import _perturbed as perturbed
from test_predict import micro

from mirascene.geometry.crop import crop_image
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE
from mirascene.reconstruction import predict as predict_module
from mirascene.reconstruction.baselines import DECODED
from mirascene.reconstruction.outputs import write_reconstruction
from mirascene.reconstruction.pipeline import ReconstructionConfig, Reconstructor
from mirascene.reconstruction.predict import load_checkpoint, load_predictor

H = W = 48


def baseline_config(kind: str):
    cfg = micro()
    layout = dataclasses.replace(cfg.layout, kind=kind, coord_cube_resolution=16)
    return dataclasses.replace(cfg, layout=layout)


@pytest.fixture(scope="module", params=["raw", "coord_cube"])
def checkpoint(request, tmp_path_factory):
    root = tmp_path_factory.mktemp(request.param)
    torch.manual_seed(0)
    cfg = baseline_config(request.param)
    perturbed(CoGenModel(cfg), 1).save_pretrained(root)
    perturbed(SparseStructureVAE(cfg.vae), 2).save_pretrained(root / "vae")
    return root


def recording(monkeypatch):
    """Record the conditions and the output of every sampler call of the predictor."""
    calls = []
    real = predict_module.sample

    def sample(model, cond, **kwargs):
        out = real(model, cond, **kwargs)
        calls.append((cond, out))
        return out

    monkeypatch.setattr(predict_module, "sample", sample)
    return calls


def umeyama_reference(src: np.ndarray, dst: np.ndarray):
    """Least-squares ``dst ~ s R src + t`` by Umeyama's SVD (TPAMI 1991, eqs. 34-42)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, d, vt = np.linalg.svd(b.T @ a / len(src))
    e = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    r = u @ e @ vt
    s = np.trace(np.diag(d) @ e) / (a**2).sum(1).mean()
    return s, r, md - s * r @ ms


def decode_independently(kind: str, model, layout: torch.Tensor):
    """``(s, R, t)`` of a layout sample ``(1, ...)`` without the stream's ``decode_pose``."""
    lc = model.config.layout
    x = layout[0].double().numpy()
    if kind == "raw":  # (log s, q, t / scene_scale); q normalised, scipy wants (x, y, z, w)
        q = x[1:5] / np.linalg.norm(x[1:5])
        return np.exp(x[0]), Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix(), x[5:] * lc.scene_scale
    g = lc.coord_cube_resolution
    idx = np.stack(np.meshgrid(*(np.arange(g),) * 3, indexing="ij"), -1).reshape(-1, 3)
    centres = (idx + 0.5) / g - 0.5  # canonical voxel centres, C order
    return umeyama_reference(centres, x * lc.scene_scale)


def test_pose_is_the_decoded_layout_and_the_cue_is_the_point_map(
    checkpoint, monkeypatch, one_object_scene
):
    model, vae = load_checkpoint(checkpoint)
    kind = model.config.layout.kind
    calls = recording(monkeypatch)
    scene, crop = one_object_scene
    pred = load_predictor(checkpoint, seed=4, device="cpu")(scene, crop, 0)
    ((cond, out),) = calls

    s, r, t = decode_independently(kind, model, out.layout)
    assert pred.pose is not None
    np.testing.assert_allclose(pred.pose.scale, s, rtol=1e-6)
    np.testing.assert_allclose(pred.pose.rotation, r, atol=1e-6)
    np.testing.assert_allclose(pred.pose.translation, t, atol=1e-5)
    # the model's own decode function gives the same pose
    (own,) = model.layout.decode_pose(out.layout)
    np.testing.assert_allclose(own.matrix, pred.pose.matrix, atol=1e-9)
    with torch.no_grad():
        occupancy = (vae.decode(out.geometry)[0, 0] > 0).numpy()
    np.testing.assert_array_equal(pred.occupancy, occupancy)
    assert not pred.ccm_valid.any() and pred.ccm.shape == (32, 32, 3)  # a baseline has no CCM

    # the layout stream's geometry cue: the crop of the input depth's point map
    batch = {
        "image": torch.from_numpy(scene.image / 255.0).float().permute(2, 0, 1)[None],
        "mask": torch.from_numpy(scene.masks[0]).float()[None, None],
        "crop_image": torch.from_numpy(crop.image).float().permute(2, 0, 1)[None],
        "crop_mask": torch.from_numpy(crop.mask).float()[None, None],
        "crop_pcm": torch.from_numpy(crop_image(scene.depth.pcm, crop.box, "nearest"))
        .float()
        .permute(2, 0, 1)[None],
    }
    with torch.no_grad():
        expected = model.encode_conditions(batch)
        flat = model.encode_conditions(batch | {"crop_pcm": batch["crop_pcm"] * 0.5})
    torch.testing.assert_close(cond.layout, expected.layout, atol=1e-5, rtol=1e-5)
    assert (flat.layout - expected.layout).abs().max() > 1e-4  # and the cue matters


def test_the_align_stage_takes_the_decoded_pose(checkpoint, tmp_path, one_object_scene):
    scene, crop = one_object_scene
    predictor = load_predictor(checkpoint, seed=4, device="cpu")
    pose = predictor(scene, crop, 0).pose
    config = ReconstructionConfig(ccm_resolution=32, solver="irls")  # the solver is not used
    for run in ("cold", "cached"):
        rec = Reconstructor(predictor, config, cache_dir=tmp_path / "stages")(scene)
        (obj,) = rec.objects
        assert obj.fit.ok and obj.fit.method == DECODED, run
        np.testing.assert_allclose(obj.fit.transform.matrix, pose.matrix, atol=1e-12)
        assert obj.correspondences == 0
    assert rec.stages["predict"]["cached"] == [0] and rec.stages["align"]["cached"] == [0]

    report = write_reconstruction(tmp_path / "out", scene, rec)
    entry = json.loads((tmp_path / "out" / "poses.json").read_text())["object_000"]
    assert entry["method"] == DECODED
    np.testing.assert_allclose(entry["matrix"], pose.matrix, atol=1e-12)
    status = report["objects"][0]["status"]
    assert status == ("ok" if len(obj.mesh.faces) else "failed")


def test_reconstruct_and_evaluate_a_baseline_checkpoint(checkpoint, tmp_path):
    """``mira-scene reconstruct --checkpoint`` of a baseline, then ``mira-scene evaluate``: every
    object that was meshed is placed by its decoded pose and scored."""
    from mirascene.assets import AssetLibrary
    from mirascene.cli.app import main
    from mirascene.data.config import data_preset
    from mirascene.data.generate import generate

    library = AssetLibrary(sources=("procedural",))
    cfg = dataclasses.replace(data_preset("tiny"), image_size=64, scene_objects=(2, 2))
    generate("scenes", tmp_path / "data", 1, cfg, library, seed=1, progress=False)
    cases, pred = tmp_path / "data" / "cases", tmp_path / "pred"
    (case,) = cases.iterdir()
    folder = pred / case.name  # one case: --out is its folder
    args = ["reconstruct", str(case), "--out", str(folder), "--checkpoint", str(checkpoint)]
    assert main([*args, "--steps", "2"]) == 0
    poses = json.loads((folder / "poses.json").read_text())
    assert len(poses) == 2 and all(e["method"] == DECODED for e in poses.values())
    ok = sum(e["status"] == "ok" for e in poses.values())
    out = tmp_path / "eval"
    argv = ["evaluate", "--gt", str(cases), "--pred", str(pred), "--out", str(out)]
    assert main([*argv, "--samples", "512", "--emd-samples", "64", "--quiet"]) == 0
    summary = json.loads((out / "metrics.json").read_text())["summary"]
    assert ok == 2 and (summary["objects"], summary["placed"], summary["errors"]) == (2, 2, 0)
