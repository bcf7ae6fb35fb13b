"""ModelPredictor across objects and checkpoints: every object gets its own noise (a seed hashed
from the run seed and its index, so runs do not share seeds; seeds and steps range-checked), the
fingerprint follows the checkpoint's weights (not its folder), and a checkpoint whose VAE does
not fit its model is refused."""

from __future__ import annotations

import dataclasses
import hashlib
import shutil

import numpy as np
import pytest
import torch
from test_predict import _perturbed as perturbed
from test_predict import micro  # the shrunk tiny config and seeded noise of those tests

from mirascene.config import MAX_SAMPLING_STEPS, MAX_SEED
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE
from mirascene.reconstruction.predict import (
    SamplingConfig,
    load_checkpoint,
    load_predictor,
    object_seed,
)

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


def test_each_object_is_sampled_with_its_own_noise(checkpoints, twin_scene):
    p = load_predictor(checkpoints["a"], seed=5, device="cpu")
    scene, crop = twin_scene
    first, second = p(scene, crop, 0), p(scene, crop, 1)
    np.testing.assert_array_equal(first.ccm_valid, second.ccm_valid)  # the same inputs ...
    assert np.abs(first.ccm - second.ccm).max() > 1e-3  # ... other noise, another sample
    again = p(scene, crop, 1)  # and object 1's sample is itself seeded
    np.testing.assert_array_equal(again.ccm, second.ccm)
    np.testing.assert_array_equal(again.occupancy, second.occupancy)


def test_the_fingerprint_follows_the_weights_not_the_folder(checkpoints, twin_scene):
    prints = {
        n: load_predictor(path, device="cpu").fingerprint() for n, path in checkpoints.items()
    }
    assert prints["copy"] == prints["a"]  # the same files in another folder
    assert prints["b"] != prints["a"]  # the same config, other model weights
    assert prints["c"] != prints["a"]  # the same model, another VAE
    assert prints["b"] != prints["c"]
    # and the weights do change the predictions the fingerprint stands for
    scene, crop = twin_scene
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


def test_object_seeds_hash_the_run_seed_and_the_index():
    # the documented scheme, spelled out: SHA-256 of the ASCII text, first 8 bytes big-endian
    def reference(seed, k):
        text = f"mirascene/object-seed/v1:{seed}:{k}".encode("ascii")
        return int.from_bytes(hashlib.sha256(text).digest()[:8], "big")

    pairs = [(s, k) for s in range(50) for k in range(8)]
    assert all(object_seed(s, k) == reference(s, k) for s, k in pairs)
    assert object_seed(0, 1) != object_seed(1, 0)  # seed + k would make these equal
    assert len({object_seed(s, k) for s, k in pairs}) == len(pairs)  # no overlap between runs
    assert len({s + k for s, k in pairs}) < len(pairs)  # (as the old seed + k had)
    assert all(0 <= object_seed(s, k) < 2**64 for s, k in [(0, 0), (MAX_SEED, 10**6)])


def test_run_0_object_1_is_not_run_1_object_0(checkpoints, twin_scene):
    scene, crop = twin_scene  # two objects with the same crop: only the seeds differ
    run0 = load_predictor(checkpoints["a"], seed=0, device="cpu")(scene, crop, 1)
    run1 = load_predictor(checkpoints["a"], seed=1, device="cpu")(scene, crop, 0)
    assert np.abs(run0.ccm - run1.ccm).max() > 1e-3


@pytest.mark.parametrize(
    "sampling",
    [{"seed": -1}, {"seed": MAX_SEED + 1}, {"seed": True}, {"seed": 1.5}]
    + [{"steps": 0}, {"steps": MAX_SAMPLING_STEPS + 1}, {"steps": -3}],
)
def test_seeds_and_steps_out_of_range_are_refused(sampling):
    with pytest.raises(ValueError, match="must be an integer in"):
        SamplingConfig(**sampling)


def test_the_largest_seed_and_step_count_are_accepted():
    s = SamplingConfig(seed=2**63 - 1, steps=1000)
    assert (s.seed, s.steps) == (MAX_SEED, MAX_SAMPLING_STEPS) == (2**63 - 1, 1000)


def test_layout_temperature_reaches_the_sampler_and_the_fingerprint(checkpoints, twin_scene):
    """tau = 0 starts the CCM stream from zero noise: two seeds that share nothing else than
    the inputs then differ only through the geometry noise (a smaller spread than tau = 1), and
    the cache fingerprint tells the settings apart. A negative tau is refused."""
    scene, crop = twin_scene
    spread = {}
    for tau in (0.0, 1.0):
        a = load_predictor(checkpoints["a"], seed=0, layout_temperature=tau, device="cpu")
        b = load_predictor(checkpoints["a"], seed=1, layout_temperature=tau, device="cpu")
        spread[tau] = float(np.abs(a(scene, crop, 0).ccm - b(scene, crop, 0).ccm).mean())
        spread[f"fp{tau}"] = a.fingerprint()
    assert spread[0.0] < spread[1.0]
    assert spread["fp0.0"] != spread["fp1.0"]
    with pytest.raises(ValueError, match="layout temperature"):
        SamplingConfig(layout_temperature=-1.0)
