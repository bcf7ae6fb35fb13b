"""Timestep and positional embeddings, and the token grids of the shared 3D positional basis.

The shared basis (paper, Sec. "Shared Geometry-Layout Position Embedding"): geometry token
``(i, j, k)`` of the ``n^3`` token grid sits at ``(i, j, k)``; layout token ``(r, c)`` of an image
grid sits on the plane ``z = z_layout`` at ``(n + r, n + c, z_layout)``, i.e. offset by
``(n, n)`` in the first two axes so the two sets never overlap. Positions are in token units.
Either an absolute sin-cos embedding of these positions is added to the tokens, or a 3D rotary
embedding rotates the queries and keys of the joint self-attention.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


class TimestepEmbedding(nn.Module):
    """Sinusoidal features of ``scale * t`` followed by a two-layer SiLU MLP (DiT).

    Args:
        width: output width ``W``.
        frequency_dim: width of the sinusoidal features.
        scale: ``t in [0, 1]`` is embedded as ``scale * t``.
    """

    def __init__(self, width: int, frequency_dim: int = 256, scale: float = 1000.0) -> None:
        super().__init__()
        self.frequency_dim, self.scale = frequency_dim, scale
        self.mlp = nn.Sequential(
            nn.Linear(frequency_dim, width), nn.SiLU(), nn.Linear(width, width)
        )

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        """``t (B,)`` in ``[0, 1]`` -> ``(B, W)``."""
        half = self.frequency_dim // 2
        freqs = torch.exp(
            -math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=t.device) / half
        )
        args = (self.scale * t.float())[:, None] * freqs[None]
        feats = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
        return self.mlp(feats.to(self.mlp[0].weight.dtype))


def sincos_embedding(positions: torch.Tensor, width: int, theta: float = 10000.0) -> torch.Tensor:
    """Absolute sin-cos embedding of ``positions (L, A)`` (``A`` axes) -> ``(L, width)``.

    Each axis gets ``f = width // (2 A)`` frequencies ``theta^(-i / f)`` and contributes
    ``[sin(x w), cos(x w)]``; the axes are concatenated and zero padded to ``width``.
    """
    length, axes = positions.shape
    f = width // (2 * axes)
    freqs = theta ** (-torch.arange(f, dtype=torch.float32, device=positions.device) / f)
    args = positions.float()[..., None] * freqs  # (L, A, f)
    emb = torch.cat([torch.sin(args), torch.cos(args)], dim=-1).reshape(length, -1)
    return F.pad(emb, (0, width - emb.shape[1]))


def rope_axis_dims(head_dim: int, axes: int = 3) -> tuple[int, ...]:
    """Channels of each rotary axis: even, summing to ``head_dim`` (earlier axes take the extra
    pairs), e.g. ``64 -> (22, 22, 20)``."""
    pairs = head_dim // 2
    return tuple(2 * (pairs // axes + (a < pairs % axes)) for a in range(axes))


def rope_tables(
    positions: torch.Tensor, head_dim: int, theta: float = 10000.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(cos, sin)``, each ``(L, head_dim / 2)``, of a 3D rotary embedding of ``positions (L, 3)``.

    Axis ``a`` rotates its ``d_a / 2`` channel pairs by ``x_a theta^(-2 i / d_a)`` (RoFormer per
    axis, as in FLUX's ``axes_dim``)."""
    angles = []
    for a, dim in enumerate(rope_axis_dims(head_dim, positions.shape[1])):
        freqs = theta ** (
            -torch.arange(0, dim, 2, dtype=torch.float64, device=positions.device) / dim
        )
        angles.append(positions[:, a].double()[:, None] * freqs)
    angle = torch.cat(angles, dim=-1)
    return torch.cos(angle).float(), torch.sin(angle).float()


def apply_rope(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate the channel pairs ``(x_{2i}, x_{2i+1})`` of ``x (B, H, L, hd)`` by the angles of
    ``cos, sin (L, hd / 2)``."""
    x1, x2 = x[..., 0::2], x[..., 1::2]
    cos, sin = cos.to(x.dtype), sin.to(x.dtype)
    out = torch.stack([x1 * cos - x2 * sin, x1 * sin + x2 * cos], dim=-1)
    return out.flatten(-2)


def rope_pair_tables(cos: torch.Tensor, sin: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(cos, sin)`` of :func:`rope_tables` (each ``(L, hd / 2)``) -> ``(cos2, sin2)``, each
    ``(L, hd)``, for :func:`apply_rope_pairs`: every entry repeated for both channels of its
    pair, the sine negated on the pair's first channel."""
    cos2 = cos.repeat_interleave(2, dim=-1)
    sin2 = torch.stack([-sin, sin], dim=-1).flatten(-2)
    return cos2, sin2


def apply_rope_pairs(x: torch.Tensor, cos2: torch.Tensor, sin2: torch.Tensor) -> torch.Tensor:
    """:func:`apply_rope` with the tables of :func:`rope_pair_tables`, in two fused elementwise
    ops instead of four products and a stack: ``x cos2 + swap(x) sin2`` where ``swap`` exchanges
    the channels of every pair (``swap(x)_{2i} = x_{2i+1}``, ``swap(x)_{2i+1} = x_{2i}``). Equal
    to :func:`apply_rope` up to float rounding."""
    swapped = x.unflatten(-1, (-1, 2)).flip(-1).flatten(-2)
    return torch.addcmul(x * cos2.to(x.dtype), swapped, sin2.to(x.dtype))


def grid_positions(*sides: int, device: torch.device | str | None = None) -> torch.Tensor:
    """``(prod(sides), len(sides))`` integer positions of a grid in C order (last axis fastest)."""
    axes = [torch.arange(s, dtype=torch.float32, device=device) for s in sides]
    return torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1).reshape(-1, len(sides))


def layout_plane_positions(
    native: torch.Tensor, offset: float, z_layout: float = 0.0
) -> torch.Tensor:
    """Shared-basis positions of layout tokens with native grid positions ``native (L, A)``.

    ``A = 2`` (an image grid ``(r, c)``, or a row of tokens): ``(offset + r, offset + c,
    z_layout)``, on the plane ``z = z_layout``. ``A = 3`` (a 3D grid ``(i, j, k)``):
    ``(offset + i, offset + j, z_layout + k)``, stacked on that plane."""
    out = torch.full((native.shape[0], 3), float(z_layout), device=native.device)
    out[:, :2] = native[:, :2] + offset
    if native.shape[1] == 3:
        out[:, 2] += native[:, 2]
    return out


def patchify(x: torch.Tensor, patch: int) -> torch.Tensor:
    """``(B, C, *S)`` with ``len(S)`` spatial axes -> ``(B, prod(S / p), C p^len(S))`` tokens in
    C order of the patch grid; channels of a token ordered ``(c, offsets...)``."""
    b, c, *spatial = x.shape
    n = len(spatial)
    shape = [b, c] + [v for s in spatial for v in (s // patch, patch)]
    x = x.reshape(shape)
    perm = [0, *(2 + 2 * i for i in range(n)), 1, *(3 + 2 * i for i in range(n))]
    return x.permute(perm).reshape(b, -1, c * patch**n)


def unpatchify(tokens: torch.Tensor, patch: int, grid: tuple[int, ...]) -> torch.Tensor:
    """Inverse of :func:`patchify`: ``(B, prod(grid), C p^n)`` -> ``(B, C, *(grid * p))``."""
    b, _, width = tokens.shape
    n = len(grid)
    c = width // patch**n
    x = tokens.reshape(b, *grid, c, *([patch] * n))
    perm = [0, n + 1, *(v for i in range(n) for v in (1 + i, n + 2 + i))]
    return x.permute(perm).reshape(b, c, *(g * patch for g in grid))


__all__ = [
    "TimestepEmbedding",
    "apply_rope",
    "apply_rope_pairs",
    "grid_positions",
    "layout_plane_positions",
    "patchify",
    "rope_axis_dims",
    "rope_pair_tables",
    "rope_tables",
    "sincos_embedding",
    "unpatchify",
]
