"""Model folders (``config.json`` + ``model.safetensors``) and DINOv2 loading from a local path."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from transformers import Dinov2Config, Dinov2Model

from mirascene.model import (
    CoGenModel,
    Dinov2Encoder,
    EncoderConfig,
    SparseStructureVAE,
    VAEConfig,
    build_encoder,
)


def _assert_same_state(a: torch.nn.Module, b: torch.nn.Module) -> None:
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k


@pytest.mark.parametrize(
    "layout, transformer",
    [("ccm", {}), ("raw", {"position_embedding": "rope"}), ("coord_cube", {"shared_pe": False})],
)
def test_cogen_round_trip_is_exact(layout, transformer, tmp_path, micro, batch, perturbed):
    torch.manual_seed(0)
    model = perturbed(CoGenModel(micro(layout, **transformer)), seed=2).eval()
    model.save_pretrained(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json", "model.safetensors"]
    body = json.loads((tmp_path / "config.json").read_text())
    assert body["class"] == "CoGenModel" and body["config"]["layout"]["kind"] == layout
    loaded = CoGenModel.from_pretrained(tmp_path).eval()
    assert loaded.config == model.config
    _assert_same_state(model, loaded)
    g = torch.Generator().manual_seed(0)
    xg = torch.randn(model.geometry_shape(1), generator=g)
    xl = torch.randn(model.layout_shape(1), generator=g)
    b = batch(model.config, 1)
    with torch.no_grad():
        a = model(xg, xl, torch.tensor([0.4]), model.encode_conditions(b))
        c = loaded(xg, xl, torch.tensor([0.4]), loaded.encode_conditions(b))
    assert torch.equal(a.geometry, c.geometry) and torch.equal(a.layout, c.layout)


def test_vae_round_trip_and_class_check(tmp_path):
    torch.manual_seed(0)
    vae = SparseStructureVAE(VAEConfig(resolution=16, channels=(8, 16), res_blocks=1))
    vae.save_pretrained(tmp_path / "vae")
    loaded = SparseStructureVAE.from_pretrained(tmp_path / "vae")
    _assert_same_state(vae, loaded)
    occ = (torch.rand(1, 1, 16, 16, 16) > 0.8).float()
    with torch.no_grad():
        assert torch.equal(vae.decode(vae.encode(occ).mean), loaded.decode(loaded.encode(occ).mean))
    with pytest.raises(ValueError, match="SparseStructureVAE"):
        CoGenModel.from_pretrained(tmp_path / "vae")


def _tiny_dinov2_config() -> Dinov2Config:
    return Dinov2Config(
        hidden_size=32,
        num_hidden_layers=2,
        num_attention_heads=2,
        intermediate_size=64,
        image_size=28,
        patch_size=14,
    )


def test_dinov2_loads_from_a_local_folder_only(tmp_path, micro, batch):
    torch.manual_seed(0)
    reference = Dinov2Model(_tiny_dinov2_config()).eval()
    reference.save_pretrained(tmp_path / "dinov2")
    encoder = Dinov2Encoder.from_pretrained(tmp_path / "dinov2").eval()
    assert encoder.config == EncoderConfig(
        kind="dinov2", image_size=28, patch_size=14, hidden_size=32, layers=2, heads=2
    )
    assert encoder.tokens_per_image == 4
    images = torch.rand(2, 3, 40, 40)
    with torch.no_grad():
        tokens = encoder(images)
        x = torch.nn.functional.interpolate(images, size=(28, 28), mode="bilinear", antialias=True)
        x = (x - encoder.mean) / encoder.std
        hidden = reference(pixel_values=x, output_hidden_states=True).hidden_states[-1][:, 1:]
    assert tokens.shape == (2, 4, 32)
    torch.testing.assert_close(tokens, torch.nn.functional.layer_norm(hidden, (32,)))
    with pytest.raises(ValueError, match="dinov2-large does not exist"):
        Dinov2Encoder.from_pretrained(tmp_path / "facebook" / "dinov2-large")

    # the co-generation model with this encoder: frozen, and its weights saved with the model
    cfg = dataclasses.replace(micro(), encoder=encoder.config)
    model = CoGenModel(cfg, encoder=encoder)
    assert not any(p.requires_grad for p in model.encoder.parameters())
    with torch.no_grad():
        cond = model.encode_conditions(batch(cfg, 1))
    assert cond.geometry.shape == (1, 16, 32)
    model.save_pretrained(tmp_path / "model")
    _assert_same_state(model, CoGenModel.from_pretrained(tmp_path / "model"))
    assert isinstance(build_encoder(cfg.encoder), Dinov2Encoder)
