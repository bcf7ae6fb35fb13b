"""Shared fixtures of the training tests: a micro model config, a micro training config, a few
generated samples at matching sizes, and a single intra-op thread."""

from __future__ import annotations

import dataclasses

import pytest

from mirascene.model import ModelConfig, tiny
from mirascene.train import train_preset

DATA_SIZES = {"image_size": 64, "ccm_resolution": 32, "occupancy_resolution": 16}


def micro_model(layout: str = "ccm") -> ModelConfig:
    """``tiny`` shrunk for fast tests (as ``tests/model/conftest.py``): occupancy 16^3 ->
    latent 8^3 (patch 2), CCM 32 / patch 8, Coord Cube 16^3 / patch 4, 2 x 64 x 4 MoT, a conv
    encoder at 32 px."""
    cfg = tiny(layout)
    return dataclasses.replace(
        cfg,
        vae=dataclasses.replace(cfg.vae, resolution=16, channels=(8, 16), middle_blocks=0),
        encoder=dataclasses.replace(cfg.encoder, image_size=32, hidden_size=32, layers=1),
        layout=dataclasses.replace(
            cfg.layout, ccm_resolution=32, coord_cube_resolution=16, coord_cube_patch=4
        ),
        transformer=dataclasses.replace(
            cfg.transformer, width=64, depth=2, heads=4, geometry_patch=2
        ),
    )


def micro_train(stage: str = "pretrain", layout: str = "ccm", **changes):
    """The ``tiny`` training preset for a handful of steps of batch 2."""
    base = train_preset("tiny", stage, layout)
    settings = {
        "steps": 5,
        "batch_size": 2,
        "log_every": 1,
        "val_every": 0,
        "checkpoint_every": 100,
        "val_samples": 2,
        "val_sampling_steps": 2,
    }
    return dataclasses.replace(base, **{**settings, **changes})


def make_data(out, count: int = 4, seed: int = 0, preset: str = "micro") -> str:
    """``count`` object views (procedural assets) at the micro sizes (or ``tiny``'s)."""
    from mirascene.assets import AssetLibrary
    from mirascene.data.config import data_preset
    from mirascene.data.generate import generate

    cfg = data_preset("tiny")
    if preset == "micro":
        cfg = dataclasses.replace(cfg, **DATA_SIZES, coord_cube_resolution=16, min_visible_pixels=8)
    library = AssetLibrary(sources=("procedural",))
    generate("objects", out, count, cfg, library, seed=seed, progress=False)
    return str(out)


@pytest.fixture(scope="session")
def data_dir(tmp_path_factory) -> str:
    return make_data(tmp_path_factory.mktemp("data") / "objects")


@pytest.fixture
def micro():
    """:func:`micro_model`."""
    return micro_model


@pytest.fixture
def micro_cfg():
    """:func:`micro_train`."""
    return micro_train


@pytest.fixture
def new_data():
    """:func:`make_data`."""
    return make_data
