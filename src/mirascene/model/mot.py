"""The geometry-layout co-generation transformer (paper, Sec. "Geometry-Layout Co-Generation" and
Appendix "Architecture and Image Conditioning").

A Mixture-of-Transformers DiT with two experts. The geometry expert denoises the VAE latent grid
``(B, C, D, D, D)``, patchified into ``n^3`` tokens (``n = D / p``); the layout expert denoises
the layout sample of :mod:`mirascene.model.layouts` (the CCM by default). Every block keeps
modality-specific adaLN modulation, norms, QKV and output projections, cross-attention and MLPs,
and runs one joint self-attention over ``[geometry; layout]`` tokens (``joint_attention=False``:
each stream attends only to itself). Positions come from the shared 3D basis of
:mod:`mirascene.model.embeddings`.

:class:`CoGenModel` adds the image conditioning and is the model the training loop and the
sampler use. Its batch interface reads the dict of ``mirascene.data.dataset.SampleDataset``
(collated, leading batch axis ``B``):

- ``image (B, 3, H, W)`` and ``crop_image (B, 3, R, R)`` in ``[0, 1]``, ``mask (B, 1, H, W)``,
  ``crop_mask (B, 1, R, R)``: encoded to patch tokens, plus learned type embeddings; the
  geometry expert cross-attends to all four, the CCM expert to image and mask (and sees crop
  RGB and mask concatenated with its input);
- ``crop_pcm (B, 3, R, R)`` (Raw and Coord Cube only): the crop's scene points (0 = invalid),
  patch-embedded into extra layout condition tokens;
- layout targets (``ccm``, ``ccm_valid`` / ``raw_pose`` / ``coord_cube``): read by the layout
  stream's ``encode_target``; ``occupancy (B, 1, N, N, N)``: by the VAE.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.checkpoint import checkpoint

from mirascene.model.checkpoint import load_pretrained, save_pretrained
from mirascene.model.config import ModelConfig
from mirascene.model.embeddings import (
    TimestepEmbedding,
    apply_rope_pairs,
    grid_positions,
    layout_plane_positions,
    patchify,
    rope_pair_tables,
    rope_tables,
    sincos_embedding,
    unpatchify,
)
from mirascene.model.encoders import build_encoder, resize_images
from mirascene.model.layouts import LAYOUT_STREAMS, LayoutStream


@dataclass(frozen=True)
class Conditions:
    """Condition tokens of a batch (:meth:`CoGenModel.encode_conditions`)."""

    geometry: torch.Tensor
    """``(B, T_g, C)``: cross-attention context of the geometry expert (zeroed for CFG)."""
    layout: torch.Tensor
    """``(B, T_l, C)``: cross-attention context of the layout expert (kept for CFG)."""
    pixels: torch.Tensor | None = None
    """``(B, 4, R, R)`` crop RGB and mask concatenated with the noisy CCM; ``None`` otherwise."""


@dataclass(frozen=True)
class MoTOutput:
    """Velocity predictions of both streams."""

    geometry: torch.Tensor
    """``(B, C, D, D, D)``, like the latent."""
    layout: torch.Tensor
    """Shaped like the layout sample (``(B, 3, R, R)`` for the CCM)."""


@dataclass(frozen=True)
class TokenPositions:
    """Token positions in the shared 3D basis, token units."""

    geometry: torch.Tensor
    """``(n^3, 3)`` grid indices ``(i, j, k)``."""
    layout: torch.Tensor
    """``(L, 3)``; the CCM's on the plane ``z = z_layout``, offset by ``(n, n)``."""


class HeadRMSNorm(nn.Module):
    """RMS norm over the channels of each head, learned gain per head: ``(B, H, L, hd)``."""

    def __init__(self, heads: int, head_dim: int) -> None:
        super().__init__()
        self.gain = nn.Parameter(torch.ones(heads, 1, head_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # x * rsqrt(mean(x^2) + eps), in float32: one fused kernel (F.rms_norm)
        x32 = F.rms_norm(x.float(), x.shape[-1:], eps=1e-6)
        return (x32 * self.gain.float()).to(x.dtype)


def _split_heads(x: torch.Tensor, heads: int) -> torch.Tensor:
    b, n, w = x.shape
    return x.view(b, n, heads, w // heads).transpose(1, 2)


def _merge_heads(x: torch.Tensor) -> torch.Tensor:
    b, h, n, d = x.shape
    return x.transpose(1, 2).reshape(b, n, h * d)


def _modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """``LayerNorm(x) (1 + scale) + shift`` (one fused multiply-add)."""
    return torch.addcmul(shift, F.layer_norm(x, x.shape[-1:], eps=1e-6), 1 + scale)


class Expert(nn.Module):
    """One modality's parameters in a MoT block: adaLN modulation (6 vectors), self-attention
    QKV / output, cross-attention to its own condition tokens, MLP."""

    def __init__(self, width: int, heads: int, cond_dim: int, mlp_ratio: float, qk_norm: bool):
        super().__init__()
        self.heads, hd = heads, width // heads
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 6 * width))
        self.qkv = nn.Linear(width, 3 * width)
        self.out = nn.Linear(width, width)
        self.cross_norm = nn.LayerNorm(width, eps=1e-6)
        self.cross_q = nn.Linear(width, width)
        self.cross_kv = nn.Linear(cond_dim, 2 * width)
        self.cross_out = nn.Linear(width, width)

        def norm() -> nn.Module:
            return HeadRMSNorm(heads, hd) if qk_norm else nn.Identity()

        self.q_norm, self.k_norm = norm(), norm()
        self.cross_q_norm, self.cross_k_norm = norm(), norm()
        hidden = int(width * mlp_ratio)
        self.mlp = nn.Sequential(
            nn.Linear(width, hidden), nn.GELU(approximate="tanh"), nn.Linear(hidden, width)
        )

    def qkv_heads(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(B, L, W)`` -> normalised ``q, k`` and ``v``, each ``(B, H, L, hd)``."""
        q, k, v = (_split_heads(t, self.heads) for t in self.qkv(h).chunk(3, dim=-1))
        return self.q_norm(q), self.k_norm(k), v

    def cross(self, x: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """Cross-attention of ``x (B, L, W)`` to ``context (B, T, C)`` -> ``(B, L, W)``."""
        q = self.cross_q_norm(_split_heads(self.cross_q(self.cross_norm(x)), self.heads))
        k, v = (_split_heads(t, self.heads) for t in self.cross_kv(context).chunk(2, dim=-1))
        o = F.scaled_dot_product_attention(q, self.cross_k_norm(k), v)
        return self.cross_out(_merge_heads(o))


class MoTBlock(nn.Module):
    """A Mixture-of-Transformers block: per-expert parameters, one joint self-attention."""

    def __init__(self, config: ModelConfig, cond_dim: int) -> None:
        super().__init__()
        t = config.transformer
        self.joint = t.joint_attention
        self.geometry, self.layout = (
            Expert(t.width, t.heads, cond_dim, t.mlp_ratio, t.qk_norm) for _ in range(2)
        )

    def forward(self, xg, xl, temb, cond: Conditions, rope=None):
        """``xg (B, N_g, W)``, ``xl (B, N_l, W)``, ``temb (B, W)``; ``rope``: ``(cos2, sin2)``
        of ``[geometry; layout]`` (:func:`~mirascene.model.embeddings.rope_pair_tables`), each
        ``(N_g + N_l, hd)``, or ``None``. Returns both streams."""
        g, lay = self.geometry, self.layout
        mg = g.modulation(temb)[:, None].chunk(6, dim=-1)
        ml = lay.modulation(temb)[:, None].chunk(6, dim=-1)
        qg, kg, vg = g.qkv_heads(_modulate(xg, mg[0], mg[1]))
        ql, kl, vl = lay.qkv_heads(_modulate(xl, ml[0], ml[1]))
        ng = xg.shape[1]
        if self.joint:  # RoPE is elementwise: rotate the joint sequence in one pass
            q, k = torch.cat([qg, ql], 2), torch.cat([kg, kl], 2)
            if rope is not None:
                q, k = apply_rope_pairs(q, *rope), apply_rope_pairs(k, *rope)
            o = F.scaled_dot_product_attention(q, k, torch.cat([vg, vl], 2))
            og, ol = o[:, :, :ng], o[:, :, ng:]
        else:
            if rope is not None:
                cos, sin = rope
                qg, kg = (apply_rope_pairs(x, cos[:ng], sin[:ng]) for x in (qg, kg))
                ql, kl = (apply_rope_pairs(x, cos[ng:], sin[ng:]) for x in (ql, kl))
            og = F.scaled_dot_product_attention(qg, kg, vg)
            ol = F.scaled_dot_product_attention(ql, kl, vl)
        xg = torch.addcmul(xg, mg[2], g.out(_merge_heads(og)))  # gated residuals, fused
        xl = torch.addcmul(xl, ml[2], lay.out(_merge_heads(ol)))
        xg = xg + g.cross(xg, cond.geometry)
        xl = xl + lay.cross(xl, cond.layout)
        xg = torch.addcmul(xg, mg[5], g.mlp(_modulate(xg, mg[3], mg[4])))
        xl = torch.addcmul(xl, ml[5], lay.mlp(_modulate(xl, ml[3], ml[4])))
        return xg, xl


class MoTTransformer(nn.Module):
    """The co-generation DiT: geometry and layout streams, MoT blocks, output heads.

    Args:
        config: the model config (latent shape from ``config.vae``).
        cond_dim: width ``C`` of the condition tokens.
    """

    def __init__(self, config: ModelConfig, cond_dim: int) -> None:
        super().__init__()
        t, v = config.transformer, config.vae
        self.config = config
        self.patch = t.geometry_patch
        self.grid = (v.latent_resolution // self.patch,) * 3
        token_in = v.latent_channels * self.patch**3
        self.time = TimestepEmbedding(t.width, t.frequency_dim, t.timestep_scale)
        self.geometry_in = nn.Linear(token_in, t.width)
        self.layout: LayoutStream = LAYOUT_STREAMS[config.layout.kind](config)
        self.blocks = nn.ModuleList(MoTBlock(config, cond_dim) for _ in range(t.depth))
        self.geometry_out = nn.Linear(t.width, token_in)
        self.gradient_checkpointing = False  # recompute blocks in backward (saves memory)
        self._compiled_blocks: list[nn.Module] | None = None  # compile_blocks()
        self._init_weights()

        pos = self.token_positions()
        native = self.layout.native_positions()
        rope = t.position_embedding == "rope"
        cos = sin = None
        if rope:
            lay = pos.layout if t.shared_pe else torch.zeros_like(pos.layout)  # 0: no rotation
            cos, sin = rope_tables(torch.cat([pos.geometry, lay]), t.head_dim, t.rope_theta)
        self.register_buffer("rope_cos", cos, persistent=False)
        self.register_buffer("rope_sin", sin, persistent=False)
        pairs = rope_pair_tables(cos, sin) if rope else (None, None)  # what the blocks read
        self.register_buffer("rope_cos2", pairs[0], persistent=False)
        self.register_buffer("rope_sin2", pairs[1], persistent=False)
        geometry_pe = None if rope else sincos_embedding(pos.geometry, t.width, t.rope_theta)
        if not t.shared_pe:  # a plain embedding of the layout's own grid
            layout_pe = sincos_embedding(native, t.width, t.rope_theta)
        else:
            layout_pe = None if rope else sincos_embedding(pos.layout, t.width, t.rope_theta)
        self.register_buffer("geometry_pe", geometry_pe, persistent=False)
        self.register_buffer("layout_pe", layout_pe, persistent=False)

    def _init_weights(self) -> None:
        """Xavier linears and patch convolutions, zero biases; adaLN modulations and the output
        projections zero (every block starts as the identity, every prediction as 0)."""
        for m in self.modules():
            if isinstance(m, nn.Linear | nn.Conv2d | nn.Conv3d):
                nn.init.xavier_uniform_(m.weight.view(m.weight.shape[0], -1))
                nn.init.zeros_(m.bias)
        for lin in (self.time.mlp[0], self.time.mlp[2]):
            nn.init.normal_(lin.weight, std=0.02)
        zero = [self.geometry_out, self.layout.final.modulation[1], self.layout.final.linear]
        for block in self.blocks:
            zero += [block.geometry.modulation[1], block.layout.modulation[1]]
        for m in zero:
            nn.init.zeros_(m.weight)
            nn.init.zeros_(m.bias)

    def token_positions(self) -> TokenPositions:
        """Positions of the tokens in the shared 3D basis (layout offset by ``n``)."""
        geometry = grid_positions(*self.grid)
        layout = layout_plane_positions(
            self.layout.native_positions(), self.grid[0], self.config.transformer.z_layout
        )
        return TokenPositions(geometry, layout)

    def compile_blocks(self, **options) -> None:
        """Run the blocks through ``torch.compile(block, **options)`` whenever gradients are
        enabled (training steps); without gradients (validation, sampling) they stay eager, so
        inference never waits for a compile. Parameters and ``state_dict`` are untouched."""
        self._compiled_blocks = [torch.compile(block, **options) for block in self.blocks]

    @property
    def num_tokens(self) -> tuple[int, int]:
        """``(N_g, N_l)``."""
        return self.grid[0] ** 3, self.layout.num_tokens

    def forward(
        self, geometry: torch.Tensor, layout: torch.Tensor, t: torch.Tensor, cond: Conditions
    ) -> MoTOutput:
        """``geometry (B, C, D, D, D)`` and ``layout`` noisy samples at times ``t (B,)`` ->
        velocities of both."""
        temb = self.time(t)
        xg = self.geometry_in(patchify(geometry, self.patch))
        xl = self.layout.embed(layout, cond.pixels)
        if self.geometry_pe is not None:
            xg = xg + self.geometry_pe.to(xg.dtype)
        if self.layout_pe is not None:
            xl = xl + self.layout_pe.to(xl.dtype)
        rope = None if self.rope_cos2 is None else (self.rope_cos2, self.rope_sin2)
        blocks = self.blocks
        if self._compiled_blocks is not None and torch.is_grad_enabled():
            blocks = self._compiled_blocks
        for block in blocks:
            if self.gradient_checkpointing and torch.is_grad_enabled():
                xg, xl = checkpoint(block, xg, xl, temb, cond, rope, use_reentrant=False)
            else:
                xg, xl = block(xg, xl, temb, cond, rope)
        xg = self.geometry_out(F.layer_norm(xg, xg.shape[-1:], eps=1e-6))
        return MoTOutput(unpatchify(xg, self.patch, self.grid), self.layout.head(xl, temb))


CONDITION_TYPES = ("image", "mask", "crop_image", "crop_mask", "crop_pcm")
"""Condition sources (batch keys), in the order of the learned type embeddings."""


class CoGenModel(nn.Module):
    """Image encoder + condition embeddings + :class:`MoTTransformer`: the co-generation model.

    Args:
        config: the model config.
        encoder: an encoder to use instead of ``build_encoder(config.encoder)`` (e.g. a
            pretrained ``Dinov2Encoder.from_pretrained(local_dir)``).
    """

    def __init__(self, config: ModelConfig, encoder: nn.Module | None = None) -> None:
        super().__init__()
        self.config = config
        self.encoder = build_encoder(config.encoder) if encoder is None else encoder
        if config.encoder.freeze:
            self.encoder.requires_grad_(False)
        c = self.encoder.out_dim
        self.type_embedding = nn.Parameter(torch.zeros(len(CONDITION_TYPES), c))
        self.transformer = MoTTransformer(config, c)
        self.point_map = None
        if self.layout.uses_point_map:
            p = config.layout.point_map_patch
            self.point_map = nn.Conv2d(4, c, p, stride=p)

    @property
    def layout(self) -> LayoutStream:
        return self.transformer.layout

    def geometry_shape(self, batch_size: int) -> tuple[int, ...]:
        v = self.config.vae
        return (batch_size, v.latent_channels, *(v.latent_resolution,) * 3)

    def layout_shape(self, batch_size: int) -> tuple[int, ...]:
        return self.layout.sample_shape(batch_size)

    def encode_conditions(self, batch: dict) -> Conditions:
        """Condition tokens of a batch (keys in the module docstring)."""
        size = self.config.encoder.image_size
        images = [batch[k].float() for k in CONDITION_TYPES[:4]]
        images = [resize_images(x.expand(-1, 3, -1, -1), size) for x in images]
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.config.encoder.freeze):
            feats = self.encoder(torch.cat(images)).chunk(4)
        typed = [f + e.to(f.dtype) for f, e in zip(feats, self.type_embedding)]
        layout = typed[:2]
        if self.point_map is not None:
            pcm = batch["crop_pcm"].float()
            valid = (pcm != 0).any(1, keepdim=True).float()
            x = torch.cat([pcm / self.config.layout.scene_scale, valid], 1)
            x = x.to(self.point_map.weight.dtype)
            tokens = self.point_map(x).flatten(2).transpose(1, 2)
            layout = [*typed, tokens + self.type_embedding[4].to(tokens.dtype)]
        return Conditions(torch.cat(typed, 1), torch.cat(layout, 1), self.layout.pixels(batch))

    def forward(
        self, geometry: torch.Tensor, layout: torch.Tensor, t: torch.Tensor, cond: Conditions
    ) -> MoTOutput:
        """Velocities of both streams (see :meth:`MoTTransformer.forward`)."""
        return self.transformer(geometry, layout, t, cond)

    def save_pretrained(self, directory: str | os.PathLike) -> None:
        """Write ``config.json`` and ``model.safetensors`` (all weights, encoder included)."""
        save_pretrained(self, self.config, directory)

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike) -> CoGenModel:
        """Rebuild from :meth:`save_pretrained` output (weights loaded strictly)."""
        return load_pretrained(cls, ModelConfig, directory)


__all__ = [
    "CONDITION_TYPES",
    "CoGenModel",
    "Conditions",
    "Expert",
    "MoTBlock",
    "MoTOutput",
    "MoTTransformer",
    "TokenPositions",
]
