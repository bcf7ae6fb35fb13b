"""The default ``mira-scene reconstruct`` path (no ``--checkpoint``), run as a user runs it,
predicts with the SHIPPED weights: its ``ccm/000.npy`` is what the predictor gives on a model and
VAE built from the packaged config and safetensors read here with ``safetensors`` itself (not the
project's reader), and ``report.json`` names the files' SHA-256. A reader that leaves the
weights at their random init, or a default that points elsewhere, fails here."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from safetensors.torch import load_file

import mirascene
from mirascene.cli import main
from mirascene.depth import load_depth
from mirascene.formats.images import read_image, read_masks
from mirascene.model.config import ModelConfig, config_from_dict
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE
from mirascene.reconstruction.pipeline import ReconstructionConfig, Reconstructor, SceneInput
from mirascene.reconstruction.predict import ModelPredictor, SamplingConfig

SHIPPED = Path(mirascene.__file__).parent / "weights" / "tiny-ccm"
H = W = 48


def _write_scene(folder: Path) -> list[str]:
    rng = np.random.default_rng(4)
    Image.fromarray(rng.integers(0, 256, (H, W, 3), dtype=np.uint8)).save(folder / "scene.png")
    mask = np.zeros((H, W), np.uint8)
    mask[10:38, 12:36] = 255
    Image.fromarray(mask).save(folder / "mask_000.png")
    np.save(
        folder / "depth.npy", (1.5 + np.linspace(0, 0.5, W, dtype=np.float32))[None].repeat(H, 0)
    )
    return [
        *("--image", str(folder / "scene.png"), "--masks", str(folder / "mask_000.png")),
        *("--depth", str(folder / "depth.npy"), "--fov", "60"),
    ]


def _reference_predictor() -> ModelPredictor:
    body = json.loads((SHIPPED / "config.json").read_text())
    cfg = config_from_dict(ModelConfig, body["config"])
    torch.manual_seed(123)  # another init than any the command could make
    model, vae = CoGenModel(cfg), SparseStructureVAE(cfg.vae)
    model.load_state_dict(load_file(str(SHIPPED / "model.safetensors")))
    vae.load_state_dict(load_file(str(SHIPPED / "vae" / "model.safetensors")))
    return ModelPredictor(model, vae, SamplingConfig(steps=1, seed=0), "cpu")


def test_the_default_reconstruct_path_predicts_with_the_shipped_tensors(tmp_path):
    inputs = _write_scene(tmp_path)
    out = tmp_path / "out"
    assert main(["reconstruct", *inputs, "--steps", "1", "--out", str(out)]) == 0
    ccm = np.load(out / "ccm" / "000.npy")

    image = read_image(tmp_path / "scene.png")
    scene = SceneInput(
        image,
        read_masks([tmp_path / "mask_000.png"], (H, W)),
        load_depth(tmp_path / "depth.npy", fov_deg=60, size=(H, W)),
    )
    ref = _reference_predictor()
    rec = Reconstructor(ref, ReconstructionConfig(ccm_resolution=ref.ccm_resolution))(scene)
    assert np.abs(rec.ccms[0]).max() > 0  # the object has a CCM to compare
    np.testing.assert_allclose(ccm, rec.ccms[0], atol=1e-5)

    predictor = json.loads((out / "report.json").read_text())["provenance"]["predictor"]
    for rel in ("model.safetensors", "vae/model.safetensors"):
        assert hashlib.sha256((SHIPPED / rel).read_bytes()).hexdigest() in predictor
