"""The default path of ``mira-scene demo`` and ``reconstruct`` (no ``--checkpoint``) runs the
SHIPPED weights: the predictor holds exactly the tensors of the packaged safetensors files (read
here without the project's reader), their SHA-256 match ``checksums.json`` and the fingerprint,
one seeded prediction is the sampler on those tensors, and a shipped folder whose weights were
damaged or replaced by a random init is refused at load."""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import mirascene
import mirascene.reconstruction.predict as predict
from mirascene.cli.reconstruct import build_predictor
from mirascene.depth import DepthMap, make_camera
from mirascene.geometry.crop import crop_image, crop_object
from mirascene.model.checkpoint import folder_metadata, save_weights
from mirascene.model.flow import sample
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE
from mirascene.reconstruction.pipeline import SceneInput

SHIPPED = Path(mirascene.__file__).parent / "weights" / "tiny-ccm"
"""Where pyproject.toml packages the checkpoint (``mirascene/weights/*``)."""
FILES = ("config.json", "model.safetensors", "vae/config.json", "vae/model.safetensors")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def shipped():
    """The predictor of the default reconstruct path: ``build_predictor`` with no checkpoint."""
    args = argparse.Namespace(
        oracle=False, checkpoint=None, seed=0, steps=2, layout_temperature=None, device="cpu"
    )
    return build_predictor(args, None, None)


def test_the_default_checkpoint_is_the_packaged_folder():
    assert predict.DEFAULT_CHECKPOINT.resolve() == SHIPPED.resolve()
    assert all((SHIPPED / f).is_file() for f in FILES)


def test_the_checksums_are_the_files_sha256():
    body = json.loads((SHIPPED / "checksums.json").read_text())
    assert body["algorithm"] == "sha256"
    assert body["files"] == {f: _sha256(SHIPPED / f) for f in FILES}


def _same_tensors(module: torch.nn.Module, path: Path) -> None:
    state, stored = module.state_dict(), load_file(str(path))
    assert state.keys() == stored.keys()
    for name, tensor in stored.items():
        assert torch.equal(state[name].cpu(), tensor), name


def test_the_default_predictor_holds_the_shipped_tensors(shipped):
    _same_tensors(shipped.model, SHIPPED / "model.safetensors")
    _same_tensors(shipped.vae, SHIPPED / "vae" / "model.safetensors")
    weights = [_sha256(SHIPPED / f) for f in ("model.safetensors", "vae/model.safetensors")]
    assert shipped.weights_id == ":".join(weights)
    assert shipped.weights_id in shipped.fingerprint()


def _independent_model() -> tuple[CoGenModel, SparseStructureVAE]:
    """The shipped model built from its config and tensors without the project's reader."""
    body = json.loads((SHIPPED / "config.json").read_text())
    from mirascene.model.config import ModelConfig, config_from_dict

    cfg = config_from_dict(ModelConfig, body["config"])
    model, vae = CoGenModel(cfg), SparseStructureVAE(cfg.vae)
    model.load_state_dict(load_file(str(SHIPPED / "model.safetensors")))
    vae.load_state_dict(load_file(str(SHIPPED / "vae" / "model.safetensors")))
    return model.eval(), vae.eval()


def test_one_seeded_prediction_is_the_sampler_on_the_shipped_tensors(shipped):
    h = w = 48
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    mask = np.zeros((h, w), bool)
    mask[10:38, 12:36] = True
    depth = (1.5 + np.linspace(0.0, 0.5, w, dtype=np.float32))[None].repeat(h, 0)
    scene = SceneInput(image, mask[None], DepthMap(depth, depth > 0, make_camera(w, h, 60), "t"))
    crop = crop_object(image, mask, shipped.ccm_resolution, 1.2)
    pred = shipped(scene, crop, 0)

    model, vae = _independent_model()
    r = shipped.ccm_resolution
    pcm = crop_image(scene.depth.pcm, crop.box, "nearest")
    batch = {
        "image": torch.from_numpy(image.astype(np.float32) / 255).permute(2, 0, 1)[None],
        "mask": torch.from_numpy(mask.astype(np.float32))[None, None],
        "crop_image": torch.from_numpy(crop.image.astype(np.float32)).permute(2, 0, 1)[None],
        "crop_mask": torch.from_numpy(crop.mask.astype(np.float32))[None, None],
        "crop_pcm": torch.from_numpy(pcm).permute(2, 0, 1)[None],
    }
    assert crop.image.shape[0] == r  # no resizing on either side
    seed = hashlib.sha256(b"mirascene/object-seed/v1:0:0").digest()[:8]  # documented seeding
    with torch.no_grad():
        out = sample(
            model,
            model.encode_conditions(batch),
            steps=2,
            generator=torch.Generator().manual_seed(int.from_bytes(seed, "big")),
        )
        occupancy = (vae.decode(out.geometry.float())[0, 0] > 0).numpy()
        ccm = model.layout.decode(out.layout.float())[0].permute(1, 2, 0).numpy()
    np.testing.assert_allclose(pred.ccm, ccm, atol=1e-5)
    np.testing.assert_array_equal(pred.occupancy, occupancy)


@pytest.fixture
def shipped_copy(tmp_path, monkeypatch):
    """A copy of the shipped folder that the default path loads."""
    copy = tmp_path / "tiny-ccm"
    shutil.copytree(SHIPPED, copy)
    monkeypatch.setattr(predict, "DEFAULT_CHECKPOINT", copy)
    return copy


def test_shipped_weights_replaced_by_a_random_init_are_refused(shipped_copy):
    model = predict.load_checkpoint()[0]  # the copy loads while it is intact
    torch.manual_seed(0)
    fresh = CoGenModel(model.config)  # random weights of the same config, in the same file
    save_weights(
        shipped_copy / "model.safetensors", fresh.state_dict(), folder_metadata(fresh, fresh.config)
    )
    with pytest.raises(ValueError, match=r"tiny-ccm/model\.safetensors is damaged or was replaced"):
        predict.load_predictor(device="cpu")


def test_a_flipped_bit_or_nan_in_the_shipped_vae_is_refused(shipped_copy):
    path = shipped_copy / "vae" / "model.safetensors"
    data = bytearray(path.read_bytes())
    data[-8:-4] = np.float32(np.nan).tobytes()  # the last float of the data: NaN
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"vae/model\.safetensors is damaged or was replaced"):
        predict.load_checkpoint()
    (shipped_copy / "checksums.json").unlink()  # without the digests, the NaN itself is caught
    with pytest.raises(ValueError, match=r"checksums\.json is missing"):
        predict.load_checkpoint()
    with pytest.raises(ValueError, match=r"vae/model\.safetensors: tensor .* non-finite"):
        predict.load_checkpoint(shipped_copy)
