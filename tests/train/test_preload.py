"""Preloaded training data gives the loader's batches, the VAE's latents and the same run."""

from __future__ import annotations

import pytest
import torch
from torch.utils.data import default_collate

from mirascene.data.dataset import SampleDataset
from mirascene.model.encoders import resize_images
from mirascene.model.vae import SparseStructureVAE
from mirascene.train.checkpoint import WEIGHTS, load_weights
from mirascene.train.loop import DataSpec, train
from mirascene.train.metrics import read_metrics
from mirascene.train.preload import Preloaded, stage_keys


def _losses(run) -> list[float]:
    return [r["loss"] for r in read_metrics(run) if "loss" in r]


def test_batches_are_the_loaders_items(data_dir, micro):
    cfg = micro("coord_cube")
    ds = SampleDataset(data_dir, coord_cube_resolution=cfg.layout.coord_cube_resolution)
    keys = stage_keys("pretrain", "coord_cube")
    torch.manual_seed(0)
    vae = SparseStructureVAE(cfg.vae).eval()
    memory = Preloaded(ds, keys, cfg.encoder.image_size, vae, chunk=3)
    order = [2, 0, 3]
    got = memory.batch(order)
    want = default_collate([ds[i] for i in order])
    assert set(got) == {*keys, "latent"}
    for k in keys:
        w = want[k]
        if k in ("image", "mask"):  # what the encoder does at every step
            w = resize_images(w, cfg.encoder.image_size)
        torch.testing.assert_close(got[k], w, atol=1e-6, rtol=0, msg=k)
    with torch.no_grad():  # one sample at a time: the chunking does not change the latents
        single = torch.cat([vae.encode(ds[i]["occupancy"][None]).mean for i in order])
    torch.testing.assert_close(got["latent"], single, atol=1e-5, rtol=1e-5)


def test_vae_stage_keeps_occupancy_as_bool(data_dir):
    ds = SampleDataset(data_dir)
    memory = Preloaded(ds, stage_keys("vae", "ccm"))
    assert memory.tensors["occupancy"].dtype == torch.bool
    batch = memory.batch([1, 0])
    torch.testing.assert_close(batch["occupancy"], default_collate([ds[1], ds[0]])["occupancy"])
    assert memory.nbytes == memory.tensors["occupancy"].numel()


def test_drop_last_as_the_loader():
    class Items:
        def __len__(self):
            return 5

        def __getitem__(self, i):
            return {"x": torch.tensor([float(i)])}

    memory = Preloaded(Items(), ("x",))
    got = [b["x"].flatten().tolist() for b in memory.batches(iter([4, 1, 3, 0, 2]), 2, "cpu")]
    assert got == [[4.0, 1.0], [3.0, 0.0]]


@pytest.mark.parametrize(("stage", "layout"), [("pretrain", "ccm"), ("vae", "ccm")])
def test_preloaded_run_matches_the_loader_run(tmp_path, data_dir, micro, micro_cfg, stage, layout):
    # 4 samples, batch 2, 5 steps: three epochs, so the order and the epoch turns are compared
    runs = {}
    for preload in (False, True):
        cfg = micro_cfg(stage, layout, steps=5, preload=preload)
        train(cfg, micro(layout), DataSpec(data_dir), tmp_path / str(preload), progress=False)
        runs[preload] = tmp_path / str(preload)
    assert _losses(runs[False]) == pytest.approx(_losses(runs[True]), abs=1e-5)
    a, b = load_weights(runs[False] / WEIGHTS)[0], load_weights(runs[True] / WEIGHTS)[0]
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=1e-5, rtol=1e-4, msg=k)


def test_fused_optimizer_matches_the_loop(tmp_path, data_dir, micro, micro_cfg):
    weights = {}
    for fused in (False, True):
        cfg = micro_cfg("pretrain", "ccm", steps=4, fused_optimizer=fused)
        train(cfg, micro("ccm"), DataSpec(data_dir), tmp_path / str(fused), progress=False)
        weights[fused] = load_weights(tmp_path / str(fused) / WEIGHTS)[0]
    for k in weights[False]:
        torch.testing.assert_close(weights[False][k], weights[True][k], atol=1e-5, rtol=1e-4)
