"""The sparse-structure VAE (TRELLIS' SS-VAE design, as the release): a 3D convolutional VAE from
binary occupancy ``(B, 1, N, N, N)`` to a Gaussian latent ``(B, C, D, D, D)``, ``D = N / 2^(L-1)``
(``64^3 <-> 16^3 x 8`` in ``paper``), and back to occupancy logits.

Encoder: input conv, per level ``res_blocks`` residual blocks and a stride-2 conv to the next
level, middle blocks, norm-SiLU-conv to ``2 C`` channels (mean, log-variance). Decoder: the
mirror, upsampling by a conv to ``8 c`` channels and a 3D pixel shuffle. Norms are channel
LayerNorms. Loss: BCE + Dice on the sparse binary target, plus KL to ``N(0, I)``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from mirascene.model.checkpoint import load_pretrained, save_pretrained
from mirascene.model.config import VAEConfig


class ChannelNorm(nn.Module):
    """LayerNorm over the channels of ``(B, C, X, Y, Z)`` at every voxel (float32 inside)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(channels, eps=1e-6)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.norm(x.float().movedim(1, -1)).movedim(-1, 1)
        return y.to(x.dtype)


class ResBlock3d(nn.Module):
    """``x + conv(silu(norm(conv(silu(norm(x))))))``, the second conv zero-initialised."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.norm1, self.norm2 = ChannelNorm(channels), ChannelNorm(channels)
        self.conv1 = nn.Conv3d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv3d(channels, channels, 3, padding=1)
        nn.init.zeros_(self.conv2.weight)
        nn.init.zeros_(self.conv2.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv1(F.silu(self.norm1(x)))
        return x + self.conv2(F.silu(self.norm2(h)))


def pixel_shuffle_3d(x: torch.Tensor, factor: int = 2) -> torch.Tensor:
    """``(B, C f^3, X, Y, Z)`` -> ``(B, C, f X, f Y, f Z)``."""
    b, c, *s = x.shape
    c //= factor**3
    x = x.reshape(b, c, factor, factor, factor, *s).permute(0, 1, 5, 2, 6, 3, 7, 4)
    return x.reshape(b, c, *(v * factor for v in s))


class Upsample3d(nn.Module):
    def __init__(self, channels: int, out: int) -> None:
        super().__init__()
        self.conv = nn.Conv3d(channels, out * 8, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return pixel_shuffle_3d(self.conv(x), 2)


def _head(channels: int, out: int) -> nn.Sequential:
    return nn.Sequential(ChannelNorm(channels), nn.SiLU(), nn.Conv3d(channels, out, 3, padding=1))


@dataclass(frozen=True)
class LatentDistribution:
    """Diagonal Gaussian posterior ``q(z | x)``."""

    mean: torch.Tensor
    """``(B, C, D, D, D)``."""
    logvar: torch.Tensor
    """``(B, C, D, D, D)``, clamped to ``[-30, 20]``."""

    def sample(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """``mean + std * n``, ``n`` drawn from ``generator``."""
        noise = torch.randn(
            self.mean.shape, generator=generator, device=self.mean.device, dtype=self.mean.dtype
        )
        return self.mean + torch.exp(0.5 * self.logvar) * noise

    def kl(self) -> torch.Tensor:
        """``(B,)`` mean over latent elements of ``KL(q || N(0, I))``."""
        kl = 0.5 * (self.mean.pow(2) + self.logvar.exp() - 1.0 - self.logvar)
        return kl.flatten(1).mean(1)


@dataclass(frozen=True)
class VAEOutput:
    logits: torch.Tensor
    """``(B, 1, N, N, N)`` occupancy logits."""
    posterior: LatentDistribution


@dataclass(frozen=True)
class VAELoss:
    total: torch.Tensor
    """``bce + dice_weight * dice + kl_weight * kl``, a scalar."""
    bce: torch.Tensor
    dice: torch.Tensor
    kl: torch.Tensor


class SparseStructureVAE(nn.Module):
    """Occupancy VAE; see the module docstring. ``encode`` / ``decode`` / ``forward``."""

    def __init__(self, config: VAEConfig) -> None:
        super().__init__()
        self.config = config
        ch, c = config.channels, config.latent_channels
        self.encoder_in = nn.Conv3d(1, ch[0], 3, padding=1)
        enc: list[nn.Module] = []
        for i, w in enumerate(ch):
            enc += [ResBlock3d(w) for _ in range(config.res_blocks)]
            if i + 1 < len(ch):
                enc.append(nn.Conv3d(w, ch[i + 1], 2, stride=2))
        enc += [ResBlock3d(ch[-1]) for _ in range(config.middle_blocks)]
        self.encoder = nn.Sequential(*enc)
        self.encoder_out = _head(ch[-1], 2 * c)

        rev = ch[::-1]
        self.decoder_in = nn.Conv3d(c, rev[0], 3, padding=1)
        dec: list[nn.Module] = [ResBlock3d(rev[0]) for _ in range(config.middle_blocks)]
        for i, w in enumerate(rev):
            dec += [ResBlock3d(w) for _ in range(config.res_blocks)]
            if i + 1 < len(rev):
                dec.append(Upsample3d(w, rev[i + 1]))
        self.decoder = nn.Sequential(*dec)
        self.decoder_out = _head(rev[-1], 1)

    def encode(self, occupancy: torch.Tensor) -> LatentDistribution:
        """``occupancy (B, 1, N, N, N)`` in ``{0, 1}`` -> posterior over ``(B, C, D, D, D)``."""
        n = self.config.resolution
        if tuple(occupancy.shape[1:]) != (1, n, n, n):
            raise ValueError(f"expected occupancy (B, 1, {n}, {n}, {n}), got {occupancy.shape}")
        x = occupancy.to(self.encoder_in.weight.dtype)
        h = self.encoder_out(self.encoder(self.encoder_in(x)))
        mean, logvar = h.chunk(2, dim=1)
        return LatentDistribution(mean, logvar.clamp(-30.0, 20.0))

    def decode(self, latent: torch.Tensor) -> torch.Tensor:
        """``latent (B, C, D, D, D)`` -> occupancy logits ``(B, 1, N, N, N)`` (> 0: occupied)."""
        return self.decoder_out(self.decoder(self.decoder_in(latent)))

    def forward(
        self, occupancy: torch.Tensor, generator: torch.Generator | None = None
    ) -> VAEOutput:
        """Encode, sample the posterior with ``generator``, decode."""
        posterior = self.encode(occupancy)
        return VAEOutput(self.decode(posterior.sample(generator)), posterior)

    def save_pretrained(self, directory: str | os.PathLike) -> None:
        save_pretrained(self, self.config, directory)

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike) -> SparseStructureVAE:
        return load_pretrained(cls, VAEConfig, directory)


def vae_loss(output: VAEOutput, occupancy: torch.Tensor, config: VAEConfig) -> VAELoss:
    """BCE (mean over voxels) + soft Dice (per sample, averaged) + KL, weighted by ``config``."""
    target = occupancy.to(output.logits.dtype)
    bce = F.binary_cross_entropy_with_logits(output.logits, target)
    p = torch.sigmoid(output.logits).flatten(1)
    y = target.flatten(1)
    dice = 1.0 - ((2 * (p * y).sum(1) + 1.0) / (p.sum(1) + y.sum(1) + 1.0)).mean()
    kl = output.posterior.kl().mean()
    total = bce + config.dice_weight * dice + config.kl_weight * kl
    return VAELoss(total, bce, dice, kl)


__all__ = [
    "LatentDistribution",
    "SparseStructureVAE",
    "VAELoss",
    "VAEOutput",
    "pixel_shuffle_3d",
    "vae_loss",
]
