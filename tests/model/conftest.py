"""Shared fixtures of the model tests: a micro config, synthetic batches in the dataset's format,
seeded weight perturbation (the zero-initialised gates and heads would hide coupling) and a
single intra-op thread."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from mirascene.model import ModelConfig, tiny


def micro_config(layout: str = "ccm", **transformer) -> ModelConfig:
    """``tiny`` shrunk further for fast tests: occupancy 16^3 -> latent 8^3 (patch 2, 64
    tokens), CCM 32 / patch 8 (16 tokens), Coord Cube 16^3 / patch 4 (64 tokens), 2 x 64 x 4
    MoT, a conv encoder at 32 px (16 tokens per image, width 32)."""
    cfg = tiny(layout)
    return dataclasses.replace(
        cfg,
        vae=dataclasses.replace(cfg.vae, resolution=16, channels=(8, 16), middle_blocks=0),
        encoder=dataclasses.replace(cfg.encoder, image_size=32, hidden_size=32, layers=1),
        layout=dataclasses.replace(
            cfg.layout,
            ccm_resolution=32,
            ccm_patch=8,
            coord_cube_resolution=16,
            coord_cube_patch=4,
            point_map_patch=8,
        ),
        transformer=dataclasses.replace(
            cfg.transformer, width=64, depth=2, heads=4, geometry_patch=2, **transformer
        ),
    )


def make_batch(config: ModelConfig, batch_size: int = 2, seed: int = 0) -> dict:
    """A random batch with the keys and shapes of a collated ``SampleDataset`` batch."""
    g = torch.Generator().manual_seed(seed)
    b, h = batch_size, 48
    r, n = config.layout.ccm_resolution, config.vae.resolution
    cube = config.layout.coord_cube_resolution
    q = torch.nn.functional.normalize(torch.randn(b, 4, generator=g), dim=1)
    q = q * torch.where(q[:, :1] < 0, -1.0, 1.0)
    return {
        "image": torch.rand(b, 3, h, h, generator=g),
        "mask": (torch.rand(b, 1, h, h, generator=g) > 0.5).float(),
        "crop_image": torch.rand(b, 3, r, r, generator=g),
        "crop_mask": (torch.rand(b, 1, r, r, generator=g) > 0.5).float(),
        "ccm": torch.rand(b, 3, r, r, generator=g) - 0.5,
        "ccm_valid": torch.rand(b, 1, r, r, generator=g) > 0.4,
        "crop_pcm": torch.randn(b, 3, r, r, generator=g),
        "occupancy": (torch.rand(b, 1, n, n, n, generator=g) > 0.9).float(),
        "raw_pose": torch.cat(
            [torch.rand(b, 1, generator=g) + 0.5, q, torch.randn(b, 3, generator=g)], dim=1
        ),
        "coord_cube": torch.randn(b, cube**3, 3, generator=g),
    }


def perturb(model: torch.nn.Module, seed: int = 0, std: float = 0.05) -> torch.nn.Module:
    """Add seeded Gaussian noise to every parameter, in ``named_parameters`` order."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for _, p in model.named_parameters():
            p.add_(torch.randn(p.shape, generator=g) * std)
    return model


@pytest.fixture
def micro():
    return micro_config


@pytest.fixture
def batch():
    return make_batch


@pytest.fixture
def perturbed():
    return perturb
