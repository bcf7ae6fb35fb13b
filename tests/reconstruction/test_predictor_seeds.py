"""ModelPredictor across objects and checkpoints: every object gets its own noise, the
fingerprint follows the checkpoint's weights (not its folder), and a checkpoint whose VAE does
not fit its model is refused."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest
import torch
from test_predict import _perturbed as perturbed
from test_predict import micro  # the shrunk tiny config and seeded noise of those tests

from mirascene.depth import DepthMap, make_camera
from mirascene.geometry.crop import crop_object
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE
from mirascene.reconstruction.pipeline import SceneInput
from mirascene.reconstruction.predict import load_checkpoint, load_predictor

H = W = 48


def write_checkpoint(root, model_seed, vae_seed, cfg=None, vae_cfg=None):
    """A checkpoint folder of ``cfg`` (default :func:`micro`) with seeded weights."""
    cfg = cfg or micro()
    torch.manual_seed(0)  # the same initial weights: only the perturbation seeds differ
    perturbed(CoGenModel(cfg), model_seed).save_pretrained(root)
    perturbed(SparseStructureVAE(vae_cfg or cfg.vae), vae_seed).save_pretrained(root / "vae")
    return root


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """``a``; ``b``: ``a``'s config, other model weights; ``c``: ``a``'s model, another VAE;
    ``copy``: ``a`` in another folder."""
    root = tmp_path_factory.mktemp("ckpts")
    a = write_checkpoint(root / "a", 1, 2)
    shutil.copytree(a, root / "copy")
    return {
        "a": a,
        "b": write_checkpoint(root / "b", 3, 2),
        "c": write_checkpoint(root / "c", 1, 4),
        "copy": root / "copy",
    }


def twin_scene():
    """Two objects with the same mask (so the same crop) in front of a tilted plane."""
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    mask = np.zeros((H, W), bool)
    mask[12:36, 10:34] = True
    depth = (1.5 + np.linspace(0.0, 0.6, W, dtype=np.float32))[None].repeat(H, 0)
    camera = make_camera(W, H, fov_deg=60)
    scene = SceneInput(image, np.stack([mask, mask]), DepthMap(depth, depth > 0, camera, "test"))
    return scene, crop_object(image, mask, 32, 1.2)


def test_each_object_is_sampled_with_its_own_noise(checkpoints):
    p = load_predictor(checkpoints["a"], seed=5, device="cpu")
    scene, crop = twin_scene()
    first, second = p(scene, crop, 0), p(scene, crop, 1)
    np.testing.assert_array_equal(first.ccm_valid, second.ccm_valid)  # the same inputs ...
    assert np.abs(first.ccm - second.ccm).max() > 1e-3  # ... other noise, another sample
    again = p(scene, crop, 1)  # and object 1's sample is itself seeded
    np.testing.assert_array_equal(again.ccm, second.ccm)
    np.testing.assert_array_equal(again.occupancy, second.occupancy)


def test_the_fingerprint_follows_the_weights_not_the_folder(checkpoints):
    prints = {
        n: load_predictor(path, device="cpu").fingerprint() for n, path in checkpoints.items()
    }
    assert prints["copy"] == prints["a"]  # the same files in another folder
    assert prints["b"] != prints["a"]  # the same config, other model weights
    assert prints["c"] != prints["a"]  # the same model, another VAE
    assert prints["b"] != prints["c"]
    # and the weights do change the predictions the fingerprint stands for
    scene, crop = twin_scene()
    ccm = {n: load_predictor(checkpoints[n], device="cpu")(scene, crop, 0).ccm for n in "ab"}
    assert np.abs(ccm["a"] - ccm["b"]).max() > 1e-3


def test_a_vae_that_does_not_fit_the_model_is_refused(tmp_path):
    cfg = micro()
    other = dataclasses.replace(cfg.vae, channels=(16, 16))  # same latent shape, other VAE
    assert other != cfg.vae and other.latent_channels == cfg.vae.latent_channels
    path = write_checkpoint(tmp_path / "mixed", 1, 2, cfg, vae_cfg=other)
    assert SparseStructureVAE.from_pretrained(path / "vae").config == other  # loads on its own
    with pytest.raises(ValueError, match=r"(?i)vae"):
        load_checkpoint(path)
    with pytest.raises(ValueError, match=r"(?i)vae"):
        load_predictor(path, device="cpu")
    # the same folder with the model's own VAE config loads
    write_checkpoint(tmp_path / "fit", 1, 2, cfg)
    model, vae = load_checkpoint(tmp_path / "fit")
    assert vae.config == model.config.vae
