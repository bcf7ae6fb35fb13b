"""The model's batch interface on real data-engine samples (``SampleDataset`` + ``DataLoader``)."""

from __future__ import annotations

import pytest
import torch
from torch.utils.data import DataLoader

from mirascene.assets import AssetLibrary
from mirascene.data.config import data_preset
from mirascene.data.dataset import SampleDataset
from mirascene.data.generate import generate
from mirascene.model import CoGenModel, SparseStructureVAE, flow_loss, sample, tiny


@pytest.fixture(scope="module")
def loader(tmp_path_factory):
    out = tmp_path_factory.mktemp("scenes")
    lib = AssetLibrary(sources=("procedural",))
    generate("scenes", out, 1, data_preset("tiny"), lib, seed=3, progress=False)
    return DataLoader(SampleDataset(out), batch_size=2)


@pytest.mark.parametrize("layout", ["ccm", "raw", "coord_cube"])
def test_tiny_trains_and_samples_on_dataset_batches(layout, loader):
    batch = next(iter(loader))
    cfg = tiny(layout)
    torch.manual_seed(0)
    model, vae = CoGenModel(cfg), SparseStructureVAE(cfg.vae)
    with torch.no_grad():
        latent = vae.encode(batch["occupancy"]).mean
    loss = flow_loss(model, batch, latent, cfg.flow, torch.Generator().manual_seed(0))
    loss.total.backward()
    assert torch.isfinite(loss.total)
    grads = [p.grad for p in model.transformer.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    with torch.no_grad():
        out = sample(model, model.encode_conditions(batch), steps=2, generator=torch.Generator())
        decoded = model.layout.decode(out.layout)
        occupancy = vae.decode(out.geometry) > 0
    assert occupancy.shape == batch["occupancy"].shape
    target = {"ccm": "ccm", "raw": "raw_pose", "coord_cube": "coord_cube"}[layout]
    assert decoded.shape == batch[target].shape
    if layout != "ccm":
        assert len(model.layout.decode_pose(out.layout)) == 2
