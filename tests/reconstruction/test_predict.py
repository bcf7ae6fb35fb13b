"""ModelPredictor: the inference conditions are the training conditions (against the sampler
called on a SampleDataset batch), seeded determinism, fingerprints, checkpoint errors."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest
import torch

from mirascene.assets import AssetLibrary
from mirascene.data.config import data_preset
from mirascene.data.dataset import SampleDataset
from mirascene.data.generate import generate
from mirascene.depth import DepthMap
from mirascene.geometry.crop import crop_image
from mirascene.geometry.types import ObjectCrop
from mirascene.model import tiny
from mirascene.model.flow import sample
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE
from mirascene.reconstruction.pipeline import SceneInput
from mirascene.reconstruction.predict import (
    ModelPredictor,
    SamplingConfig,
    load_checkpoint,
    load_predictor,
)


def micro():
    cfg = tiny()
    return dataclasses.replace(
        cfg,
        vae=dataclasses.replace(cfg.vae, resolution=16, channels=(8, 16), middle_blocks=0),
        encoder=dataclasses.replace(cfg.encoder, image_size=32, hidden_size=32, layers=1),
        layout=dataclasses.replace(cfg.layout, ccm_resolution=32),
        transformer=dataclasses.replace(cfg.transformer, width=64, depth=2, heads=4),
        flow=dataclasses.replace(cfg.flow, steps=3),
    )


def _perturbed(module, seed):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():  # zero-initialised heads would make every output 0
            p.add_(torch.randn(p.shape, generator=g) * 0.05)
    return module


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    root = tmp_path_factory.mktemp("ckpt")
    torch.manual_seed(0)
    cfg = micro()
    _perturbed(CoGenModel(cfg), 1).save_pretrained(root)
    _perturbed(SparseStructureVAE(cfg.vae), 2).save_pretrained(root / "vae")
    return root


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("objects")
    cfg = dataclasses.replace(
        data_preset("tiny"), image_size=48, ccm_resolution=32, occupancy_resolution=16
    )
    generate("objects", out, 2, cfg, AssetLibrary(sources=("procedural",)), seed=3, progress=0)
    return SampleDataset(out)


def _scene_and_crop(s):
    h, w = s.mask.shape
    depth = DepthMap(np.ones((h, w), np.float32), np.ones((h, w), bool), s.camera, "test")
    scene = SceneInput(s.image, s.mask[None], depth)
    crop = ObjectCrop(s.crop_image.astype(np.float32) / 255.0, s.crop_mask.astype(bool), s.box)
    return scene, crop


def test_prediction_is_the_sampler_on_the_training_batch(checkpoint, data):
    model, vae = load_checkpoint(checkpoint)
    predictor = ModelPredictor(model, vae, SamplingConfig(seed=7))
    scene, crop = _scene_and_crop(data.sample(0))
    pred = predictor(scene, crop, 0)

    # reference: the training batch of the same sample, through the sampler and the decoders
    batch = {k: v[None] for k, v in data[0].items()}
    # the crop's point map comes from the scene's depth (here a plane, not the rendered one)
    pcm = crop_image(scene.depth.pcm, crop.box, "nearest")
    batch["crop_pcm"] = torch.from_numpy(pcm).permute(2, 0, 1)[None]
    # object 0 of run seed 7: the documented SHA-256 seed (predict.object_seed), spelled out
    seed = hashlib.sha256(b"mirascene/object-seed/v1:7:0").digest()[:8]
    g = torch.Generator().manual_seed(int.from_bytes(seed, "big"))
    with torch.no_grad():
        out = sample(model, model.encode_conditions(batch), generator=g)
        occ = (vae.decode(out.geometry)[0, 0] > 0).numpy()
        ccm = model.layout.decode(out.layout)[0].permute(1, 2, 0).numpy()
    np.testing.assert_allclose(pred.ccm, ccm, atol=1e-6)
    np.testing.assert_array_equal(pred.occupancy, occ)
    np.testing.assert_array_equal(pred.ccm_valid, crop.mask)
    assert np.abs(pred.ccm).max() <= 0.5 and pred.ccm.dtype == np.float32


def test_seeded_per_object_and_fingerprint(checkpoint, data):
    p = load_predictor(checkpoint, seed=3, device="cpu")
    scene, crop = _scene_and_crop(data.sample(1))
    a, b = p(scene, crop, 0), p(scene, crop, 0)
    np.testing.assert_array_equal(a.ccm, b.ccm)
    assert not np.array_equal(a.ccm, load_predictor(checkpoint, seed=4)(scene, crop, 0).ccm)
    assert p.fingerprint() == load_predictor(checkpoint, seed=3).fingerprint()
    assert p.fingerprint() != load_predictor(checkpoint, seed=3, steps=2).fingerprint()


def test_prediction_sees_the_depth(checkpoint, data):
    """The CCM stream reads the crop's normalised point map: another depth shape changes the
    CCM, a similarity of the same points (depth x 2) does not."""
    p = load_predictor(checkpoint, seed=3)
    scene, crop = _scene_and_crop(data.sample(0))
    h, w = scene.depth.depth.shape
    tilted = 1.0 + np.linspace(0.0, 0.5, w, dtype=np.float32)[None].repeat(h, 0)
    ccm = {}
    for name, d in {"plane": tilted, "doubled": 2 * tilted, "flat": np.ones_like(tilted)}.items():
        depth = DepthMap(d, np.ones((h, w), bool), scene.depth.camera, "test")
        ccm[name] = p(SceneInput(scene.image, scene.masks, depth), crop, 0).ccm
    np.testing.assert_allclose(ccm["doubled"], ccm["plane"], atol=1e-4)
    assert np.abs(ccm["flat"] - ccm["plane"]).max() > 1e-3


def test_other_crop_sizes_are_resized(checkpoint, data):
    p = load_predictor(checkpoint)
    scene, crop = _scene_and_crop(data.sample(0))
    big = torch.nn.functional.interpolate(torch.from_numpy(crop.image).permute(2, 0, 1)[None], 64)
    crop64 = ObjectCrop(
        big[0].permute(1, 2, 0).numpy(), np.kron(crop.mask, np.ones((2, 2), bool)), crop.box
    )
    pred = p(scene, crop64, 0)
    assert pred.ccm.shape == (64, 64, 3) and pred.ccm_valid.shape == (64, 64)
    assert pred.occupancy.shape == (16, 16, 16)


def test_checkpoint_errors(checkpoint, tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_checkpoint(tmp_path / "nope")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text((checkpoint / "config.json").read_text())
    (bad / "model.safetensors").write_bytes(b"\x00garbage" * 10)
    with pytest.raises(ValueError, match=r"model\.safetensors is corrupted"):
        load_checkpoint(bad)
    (bad / "model.safetensors").write_bytes((checkpoint / "model.safetensors").read_bytes())
    with pytest.raises(ValueError, match=r"vae.config\.json is missing"):
        load_checkpoint(bad)
    (bad / "config.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"config\.json is corrupted"):
        load_checkpoint(bad)


def test_the_predictor_names_its_checkpoints_inlier_tolerance(checkpoint, tmp_path):
    """``layout.align_alpha`` travels through config.json; a config without it (an older
    checkpoint) reads as the paper's 0.02."""
    assert ModelPredictor.from_checkpoint(checkpoint).align_alpha == 0.02
    model, vae = load_checkpoint(checkpoint)
    wide = dataclasses.replace(model.config.layout, align_alpha=0.1)
    model.config = dataclasses.replace(model.config, layout=wide)
    model.save_pretrained(tmp_path)
    vae.save_pretrained(tmp_path / "vae")
    assert ModelPredictor.from_checkpoint(tmp_path).align_alpha == 0.1
    config = json.loads((tmp_path / "config.json").read_text())
    del config["config"]["layout"]["align_alpha"]
    (tmp_path / "config.json").write_text(json.dumps(config))
    assert ModelPredictor.from_checkpoint(tmp_path).align_alpha == 0.02
