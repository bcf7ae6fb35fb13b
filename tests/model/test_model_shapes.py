"""Shapes of both presets: ``tiny`` on CPU, ``paper`` on the meta device (no memory, no FLOPs)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from mirascene.model import (
    CCMLayout,
    CoGenModel,
    ModelConfig,
    MoTTransformer,
    SparseStructureVAE,
    TransformerConfig,
    VAEConfig,
    paper,
    preset,
    tiny,
)
from mirascene.model.config import (
    EncoderConfig,
    FlowConfig,
    LayoutConfig,
    config_from_dict,
    config_to_dict,
)

PAPER_PARAMETERS = 1_416_984_776
"""``CoGenModel(paper())``: 1,112,611,016 in the MoT transformer, 304,368,640 in DINOv2 ViT-L/14,
5 x 1024 condition type embeddings (counted on the meta device)."""
PAPER_VAE_PARAMETERS = 132_969_393


def _count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.mark.parametrize("layout", ["ccm", "raw", "coord_cube"])
def test_tiny_forward_shapes(layout, batch):
    cfg = tiny(layout)
    torch.manual_seed(0)
    model = CoGenModel(cfg)
    b = batch(cfg, 2)
    cond = model.encode_conditions(b)
    per_image = cfg.encoder.tokens_per_image
    assert cond.geometry.shape == (2, 4 * per_image, cfg.encoder.hidden_size)
    extra = (cfg.layout.ccm_resolution // cfg.layout.point_map_patch) ** 2
    n_layout = 2 * per_image if layout == "ccm" else 4 * per_image + extra
    assert cond.layout.shape == (2, n_layout, cfg.encoder.hidden_size)
    assert (cond.pixels is not None) == (layout == "ccm")
    xg = torch.randn(model.geometry_shape(2))
    xl = torch.randn(model.layout_shape(2))
    with torch.no_grad():
        out = model(xg, xl, torch.rand(2), cond)
    assert xg.shape == (2, 8, 8, 8, 8)
    assert out.geometry.shape == xg.shape and out.layout.shape == xl.shape
    expected_layout = {"ccm": (2, 3, 32, 32), "raw": (2, 8), "coord_cube": (2, 32**3, 3)}
    assert xl.shape == expected_layout[layout]
    tokens = {"ccm": 64, "raw": 8, "coord_cube": 512}
    assert model.transformer.num_tokens == (64, tokens[layout])


def test_paper_shapes_on_meta():
    cfg = paper()
    with torch.device("meta"):
        model = CoGenModel(cfg)
        b = {
            "image": torch.rand(1, 3, 518, 518),
            "mask": torch.rand(1, 1, 518, 518),
            "crop_image": torch.rand(1, 3, 296, 296),
            "crop_mask": torch.rand(1, 1, 296, 296),
        }
        cond = model.encode_conditions(b)
        out = model(
            torch.randn(model.geometry_shape(1)), torch.randn(model.layout_shape(1)),
            torch.rand(1), cond,
        )  # fmt: skip
    n_params = _count(model)
    print(f"paper CoGenModel parameters: {n_params:,} (transformer {_count(model.transformer):,})")
    assert n_params == PAPER_PARAMETERS
    assert model.transformer.num_tokens == (16**3, 37 * 37)
    assert cond.geometry.shape == (1, 4 * 1369, 1024) and cond.layout.shape == (1, 2 * 1369, 1024)
    assert out.geometry.shape == (1, 8, 16, 16, 16) and out.geometry.device.type == "meta"
    assert out.layout.shape == (1, 3, 296, 296)
    assert len(model.transformer.blocks) == 24
    assert model.transformer.blocks[0].geometry.qkv.weight.shape == (3 * 1024, 1024)


@pytest.mark.parametrize("layout, tokens", [("raw", 8), ("coord_cube", 16**3)])
def test_paper_baseline_tokens_on_meta(layout, tokens):
    with torch.device("meta"):
        transformer = MoTTransformer(paper(layout), cond_dim=1024)
        xl = torch.randn(transformer.layout.sample_shape(1))
    assert transformer.num_tokens == (4096, tokens)
    assert xl.shape == {"raw": (1, 8), "coord_cube": (1, 32**3, 3)}[layout]


def test_vae_shapes():
    torch.manual_seed(0)
    vae = SparseStructureVAE(tiny().vae)
    occ = (torch.rand(2, 1, 32, 32, 32) > 0.9).float()
    with torch.no_grad():
        post = vae.encode(occ)
        logits = vae.decode(post.mean)
    assert post.mean.shape == post.logvar.shape == (2, 8, 8, 8, 8)
    assert logits.shape == occ.shape
    with torch.device("meta"):
        big = SparseStructureVAE(paper().vae)
        z = big.encode(torch.rand(1, 1, 64, 64, 64))
        assert z.mean.shape == (1, 8, 16, 16, 16)
        assert big.decode(z.mean).shape == (1, 1, 64, 64, 64)
    assert _count(big) == PAPER_VAE_PARAMETERS
    with pytest.raises(ValueError, match="occupancy"):
        vae.encode(torch.zeros(1, 1, 16, 16, 16))


def test_presets_and_config_round_trip():
    assert preset("paper") == paper() and preset("tiny", "raw") == tiny("raw")
    p = paper()
    assert (p.transformer.depth, p.transformer.width, p.transformer.heads) == (24, 1024, 16)
    assert (p.layout.ccm_resolution, p.layout.ccm_patch) == (296, 8)
    assert (p.vae.resolution, p.vae.latent_resolution, p.vae.latent_channels) == (64, 16, 8)
    assert (p.flow.steps, p.flow.guidance_scale, p.flow.condition_dropout) == (30, 3.0, 0.1)
    for cfg in (paper(), tiny("coord_cube")):
        assert config_from_dict(ModelConfig, config_to_dict(cfg)) == cfg
    with pytest.raises(ValueError):
        preset("huge")


@pytest.mark.parametrize(
    "build",
    [
        lambda: VAEConfig(resolution=30, channels=(8, 16, 32)),
        lambda: EncoderConfig(image_size=100, patch_size=14),
        lambda: EncoderConfig(kind="clip"),
        lambda: LayoutConfig(kind="mesh"),
        lambda: LayoutConfig(ccm_resolution=300, ccm_patch=8),
        lambda: TransformerConfig(width=100, heads=16),
        lambda: TransformerConfig(position_embedding="learned"),
        lambda: FlowConfig(condition_dropout=1.5),
        lambda: dataclasses.replace(
            tiny(), transformer=dataclasses.replace(tiny().transformer, geometry_patch=3)
        ),
    ],
)
def test_config_validation(build):
    with pytest.raises(ValueError):
        build()


@pytest.mark.parametrize("cfg", [tiny(), paper()], ids=["tiny", "paper"])
def test_ccm_patches_fit_through_the_width(cfg):
    """A CCM token carries p^2 x 3 noisy CCM values beside p^2 x K pixel conditions (RGB, mask
    and, with ``ccm_point_map``, the normalised point map) and p^2 x 3 outputs. The noise of
    x_t cannot be compressed: when the token's inputs outnumbered the width 3.5 to 1 (the first
    tiny preset, patch 8 at width 128: 448 inputs) the samples kept pixel noise. So the noisy
    values must fit in half the width, and all inputs within 1.25 widths."""
    p, width = cfg.layout.ccm_patch, cfg.transformer.width
    k = CCMLayout(cfg).pixel_channels
    assert p * p * 3 <= width // 2
    assert p * p * (3 + k) <= 1.25 * width
