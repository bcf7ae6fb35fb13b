"""The sparse-structure VAE: loss terms, posterior sampling, a short fit."""

from __future__ import annotations

import torch

from mirascene.model import SparseStructureVAE, VAEConfig, vae_loss
from mirascene.model.vae import LatentDistribution, VAEOutput, pixel_shuffle_3d


def _occupancy(n: int = 16) -> torch.Tensor:
    c = (torch.arange(n) + 0.5) / n - 0.5
    x, y, z = torch.meshgrid(c, c, c, indexing="ij")
    r = (x**2 + y**2 + z**2).sqrt()
    return ((r - 0.3).abs() < 1.0 / n).float()[None, None]  # a spherical shell, sparse


def test_loss_terms():
    occ = _occupancy()
    zero = LatentDistribution(torch.zeros(1, 8, 4, 4, 4), torch.zeros(1, 8, 4, 4, 4))
    perfect = VAEOutput((occ * 2 - 1) * 20.0, zero)
    loss = vae_loss(perfect, occ, VAEConfig(resolution=16, channels=(8, 16, 32)))
    assert float(loss.bce) < 1e-6 and float(loss.dice) < 1e-3 and float(loss.kl) == 0.0
    wrong = vae_loss(VAEOutput(-perfect.logits, zero), occ, VAEConfig())
    assert float(wrong.dice) > 0.99 and float(wrong.bce) > 10
    shifted = LatentDistribution(torch.ones(1, 8, 4, 4, 4), torch.zeros(1, 8, 4, 4, 4))
    torch.testing.assert_close(shifted.kl(), torch.tensor([0.5]))


def test_posterior_sample_is_seeded():
    post = LatentDistribution(torch.zeros(2, 8, 4, 4, 4), torch.full((2, 8, 4, 4, 4), -2.0))
    a = post.sample(torch.Generator().manual_seed(0))
    assert torch.equal(a, post.sample(torch.Generator().manual_seed(0)))
    assert abs(a.std().item() - float(torch.exp(torch.tensor(-1.0)))) < 0.05


def test_pixel_shuffle_3d_places_channels():
    x = torch.arange(8.0).view(1, 8, 1, 1, 1)
    y = pixel_shuffle_3d(x)
    assert y.shape == (1, 1, 2, 2, 2)
    assert torch.equal(y.flatten(), torch.arange(8.0))  # channel (i, j, k) -> voxel (i, j, k)


def test_vae_reconstructs_one_shape():
    torch.manual_seed(0)
    cfg = VAEConfig(resolution=16, channels=(8, 16, 32), res_blocks=1, middle_blocks=1)
    vae = SparseStructureVAE(cfg)
    occ = _occupancy()
    opt = torch.optim.Adam(vae.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    first = None
    for _ in range(60):
        loss = vae_loss(vae(occ, g), occ, cfg)
        opt.zero_grad()
        loss.total.backward()
        opt.step()
        first = first if first is not None else loss.total.item()
    with torch.no_grad():
        recon = vae.decode(vae.encode(occ).mean) > 0
    iou = (recon & (occ > 0)).sum() / (recon | (occ > 0)).sum()
    assert loss.total.item() < first / 3 and float(iou) > 0.5
