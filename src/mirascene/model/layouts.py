"""The three layout streams of the co-generation transformer and their targets (paper, Appendix
"Details of Layout Representations", Table "Layout representation tokenization").

Every stream has the same small interface, used by :class:`mirascene.model.mot.MoTTransformer`
and :mod:`mirascene.model.flow`:

- ``sample_shape(batch_size)``: shape of the (noisy) layout sample ``x``;
- ``native_positions()``: ``(L, A)`` positions of the ``L`` tokens on the stream's own grid;
- ``embed(x, pixels) -> (B, L, W)`` tokens; ``head(h, temb) -> x``-shaped velocity;
- ``encode_target(batch) -> x0``, ``loss_mask(batch)`` (``None``: every element counts),
  ``decode(x)`` back to data units; Raw and Coord Cube also ``decode_pose(x) -> [Sim3]``.

Streams: :class:`CCMLayout` (the paper's: ``R x R x 3`` CCM with the crop concatenated, patch 8,
1369 tokens at R = 296), :class:`RawLayout` (8 tokens ``s, q, t``) and :class:`CoordCubeLayout`
(``G^3`` scene-space points, patch ``2^3``, 4096 tokens at G = 32).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mirascene.geometry.closed_form import umeyama
from mirascene.geometry.transforms import quaternion_to_matrix
from mirascene.geometry.types import Sim3
from mirascene.model.config import ModelConfig
from mirascene.model.embeddings import grid_positions, unpatchify


class AdaLNFinal(nn.Module):
    """DiT's final layer: parameter-free LayerNorm, timestep shift/scale, linear (zero init).

    ``h (B, L, W)``, ``temb (B, W)`` -> ``(B, L, out)``."""

    def __init__(self, width: int, out: int) -> None:
        super().__init__()
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 2 * width))
        self.linear = nn.Linear(width, out)
        for m in (self.modulation[1], self.linear):
            nn.init.zeros_(m.weight)
            nn.init.zeros_(m.bias)

    def forward(self, h: torch.Tensor, temb: torch.Tensor) -> torch.Tensor:
        shift, scale = self.modulation(temb)[:, None].chunk(2, dim=-1)
        return self.linear(F.layer_norm(h, h.shape[-1:], eps=1e-6) * (1 + scale) + shift)


def _check(name: str, tensor: torch.Tensor, shape: tuple) -> None:
    if tuple(tensor.shape[1:]) != tuple(shape):
        raise ValueError(f"batch[{name!r}] has shape {tuple(tensor.shape)}, expected (B, *{shape})")


def normalized_point_map(pcm: torch.Tensor, mask: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """The crop's point map centred and scaled on its masked valid pixels (a similarity-invariant
    view of the visible surface).

    With ``V = {u : mask(u) and P(u) != 0}``, ``m = mean_{u in V} P(u)`` and
    ``rho = sqrt(mean_{u in V} |P(u) - m|^2)``: ``N(u) = (P(u) - m) / (2 rho)`` on ``V`` and 0
    elsewhere. ``N`` is unchanged when every ``P(u)`` becomes ``s P(u) + t`` (``s > 0``) and turns
    with ``P`` under a rotation; an empty ``V`` gives zeros.

    Args:
        pcm: ``(B, 3, R, R)`` scene points of the crop, 0 where invalid.
        mask: ``(B, 1, R, R)`` object mask (bool or 0/1).

    Returns:
        ``(B, 3, R, R)`` float.
    """
    pcm = pcm.float()
    valid = (mask.bool() & (pcm != 0).any(1, keepdim=True)).float()
    n = valid.sum((2, 3), keepdim=True).clamp_min(1.0)
    centre = (pcm * valid).sum((2, 3), keepdim=True) / n
    d = (pcm - centre) * valid
    rho = ((d**2).sum(1, keepdim=True).sum((2, 3), keepdim=True) / n).sqrt()
    return d / (2 * rho + eps)


class CCMLayout(nn.Module):
    """The CCM stream. ``x (B, 3, R, R)``; tokens from a stride-``p`` convolution over
    ``[x, crop RGB * 2 - 1, crop mask]`` (7 channels; with ``ccm_point_map`` also the crop's
    :func:`normalized_point_map`, 10 channels), ``(R / p)^2`` of them in raster order;
    un-patchified by a final adaLN layer. Target ``x0 = ccm_scale * C`` (0 where invalid), loss
    masked to ``ccm_valid``.

    Batch keys: ``ccm (B, 3, R, R)``, ``ccm_valid (B, 1, R, R)`` bool, ``crop_image
    (B, 3, R, R)`` in ``[0, 1]``, ``crop_mask (B, 1, R, R)``; with ``ccm_point_map`` also
    ``crop_pcm (B, 3, R, R)`` (0 = invalid).
    """

    uses_point_map = False

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        lc, width = config.layout, config.transformer.width
        self.resolution, self.patch, self.scale = lc.ccm_resolution, lc.ccm_patch, lc.ccm_scale
        self.grid = (self.resolution // self.patch,) * 2
        self.num_tokens = self.grid[0] * self.grid[1]
        self.with_point_map = lc.ccm_point_map
        self.proj = nn.Conv2d(3 + self.pixel_channels, width, self.patch, stride=self.patch)
        self.final = AdaLNFinal(width, self.patch**2 * 3)

    def sample_shape(self, batch_size: int) -> tuple[int, ...]:
        return (batch_size, 3, self.resolution, self.resolution)

    def native_positions(self) -> torch.Tensor:
        """``(L, 2)`` token rows and columns ``(r, c)``."""
        return grid_positions(*self.grid)

    @property
    def pixel_channels(self) -> int:
        """``K``: channels of :meth:`pixels` (4, or 7 with the point map)."""
        return 7 if self.with_point_map else 4

    def pixels(self, batch: dict) -> torch.Tensor:
        """``(B, K, R, R)`` pixel-aligned condition: crop RGB in ``[-1, 1]``, crop mask and,
        with ``ccm_point_map``, the crop's :func:`normalized_point_map`."""
        r = self.resolution
        _check("crop_image", batch["crop_image"], (3, r, r))
        _check("crop_mask", batch["crop_mask"], (1, r, r))
        parts = [batch["crop_image"] * 2 - 1, batch["crop_mask"].float()]
        if self.with_point_map:
            if "crop_pcm" not in batch:
                raise ValueError("this CCM stream needs the crop's point map (batch['crop_pcm'])")
            _check("crop_pcm", batch["crop_pcm"], (3, r, r))
            parts.append(normalized_point_map(batch["crop_pcm"], batch["crop_mask"]))
        return torch.cat(parts, dim=1)

    def embed(self, x: torch.Tensor, pixels: torch.Tensor | None) -> torch.Tensor:
        """``x (B, 3, R, R)``, ``pixels (B, K, R, R)`` -> ``(B, L, W)``."""
        if pixels is None:
            raise ValueError("the CCM stream needs the crop pixels (Conditions.pixels)")
        h = self.proj(torch.cat([x, pixels.to(x.dtype)], dim=1))
        return h.flatten(2).transpose(1, 2)

    def head(self, h: torch.Tensor, temb: torch.Tensor) -> torch.Tensor:
        """``(B, L, W)`` -> ``(B, 3, R, R)``."""
        return unpatchify(self.final(h, temb), self.patch, self.grid)

    def encode_target(self, batch: dict) -> torch.Tensor:
        r = self.resolution
        _check("ccm", batch["ccm"], (3, r, r))
        return torch.where(batch["ccm_valid"].bool(), batch["ccm"] * self.scale, 0.0)

    def loss_mask(self, batch: dict) -> torch.Tensor:
        """``(B, 1, R, R)`` float: 1 on valid CCM pixels."""
        return batch["ccm_valid"].float()

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 3, R, R)`` sample -> canonical CCM, clamped to ``[-0.5, 0.5]^3``."""
        return (x / self.scale).clamp(-0.5, 0.5)


def _log_scale_target(raw: torch.Tensor, scene_scale: float) -> torch.Tensor:
    return torch.cat([raw[:, :1].clamp_min(1e-8).log(), raw[:, 1:5], raw[:, 5:] / scene_scale], 1)


class RawLayout(nn.Module):
    """The Raw pose stream: ``x (B, 8)``, one token per scalar of ``(log s, q_w, q_x, q_y, q_z,
    t / scene_scale)`` (a shared scalar projection plus a learned per-token embedding); a final
    adaLN layer reads one scalar per token. Batch key: ``raw_pose (B, 8)`` = ``(s, q, t)``
    with ``q_w >= 0`` (the dataset's ``raw_pose_target``).
    """

    uses_point_map = True

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        width = config.transformer.width
        self.num_tokens, self.scene_scale = config.layout.raw_tokens, config.layout.scene_scale
        self.proj = nn.Linear(1, width)
        self.token_embedding = nn.Parameter(torch.randn(self.num_tokens, width) * 0.02)
        self.final = AdaLNFinal(width, 1)

    def sample_shape(self, batch_size: int) -> tuple[int, ...]:
        return (batch_size, self.num_tokens)

    def native_positions(self) -> torch.Tensor:
        """``(8, 2)``: a row of tokens ``(0, i)``."""
        return grid_positions(1, self.num_tokens)

    def pixels(self, batch: dict) -> None:
        return None

    def embed(self, x: torch.Tensor, pixels: torch.Tensor | None = None) -> torch.Tensor:
        return self.proj(x[..., None]) + self.token_embedding.to(x.dtype)

    def head(self, h: torch.Tensor, temb: torch.Tensor) -> torch.Tensor:
        return self.final(h, temb)[..., 0]

    def encode_target(self, batch: dict) -> torch.Tensor:
        _check("raw_pose", batch["raw_pose"], (8,))
        return _log_scale_target(batch["raw_pose"].float(), self.scene_scale)

    def loss_mask(self, batch: dict) -> None:
        return None

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 8)`` sample -> ``(s, q, t)`` with ``q`` normalised to ``q_w >= 0``."""
        q = F.normalize(x[:, 1:5], dim=-1)
        q = q * torch.where(q[:, :1] < 0, -1.0, 1.0)
        return torch.cat([x[:, :1].exp(), q, x[:, 5:] * self.scene_scale], dim=1)

    def decode_pose(self, x: torch.Tensor) -> list[Sim3]:
        raw = self.decode(x).detach().double().cpu().numpy()
        rot = quaternion_to_matrix(raw[:, 1:5])
        return [Sim3(r[0], m, r[5:]) for r, m in zip(raw, rot)]


class CoordCubeLayout(nn.Module):
    """The Coord Cube stream: ``x (B, G^3, 3)`` scene-space positions ``s R x_j + t`` of the
    canonical grid centres ``x_j`` (C order, as ``mirascene.geometry.voxels.voxel_centers``),
    divided by ``scene_scale``. Tokens from a stride-``p`` 3D convolution over ``[x, 2 x_j]``
    (6 channels) on the ``G^3`` grid, ``(G / p)^3`` of them; a final adaLN layer un-patchifies.
    Batch key: ``coord_cube (B, G^3, 3)``. The pose is the least-squares Sim(3) (Umeyama) of
    the predicted points.
    """

    uses_point_map = True

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        lc, width = config.layout, config.transformer.width
        self.side, self.patch, self.scene_scale = (
            lc.coord_cube_resolution,
            lc.coord_cube_patch,
            lc.scene_scale,
        )
        self.grid = (self.side // self.patch,) * 3
        self.num_tokens = self.grid[0] ** 3
        centres = (grid_positions(*(self.side,) * 3) + 0.5) / self.side - 0.5  # voxel_centers
        self.register_buffer("centres", centres, persistent=False)
        self.proj = nn.Conv3d(6, width, self.patch, stride=self.patch)
        self.final = AdaLNFinal(width, self.patch**3 * 3)

    def sample_shape(self, batch_size: int) -> tuple[int, ...]:
        return (batch_size, self.side**3, 3)

    def native_positions(self) -> torch.Tensor:
        """``(L, 3)`` token grid indices ``(i, j, k)``."""
        return grid_positions(*self.grid)

    def pixels(self, batch: dict) -> None:
        return None

    def _volume(self, points: torch.Tensor) -> torch.Tensor:
        return points.transpose(1, 2).reshape(points.shape[0], 3, *(self.side,) * 3)

    def embed(self, x: torch.Tensor, pixels: torch.Tensor | None = None) -> torch.Tensor:
        canon = (2 * self.centres).to(x.dtype).expand(x.shape[0], -1, -1)
        h = self.proj(torch.cat([self._volume(x), self._volume(canon)], dim=1))
        return h.flatten(2).transpose(1, 2)

    def head(self, h: torch.Tensor, temb: torch.Tensor) -> torch.Tensor:
        vol = unpatchify(self.final(h, temb), self.patch, self.grid)  # (B, 3, G, G, G)
        return vol.flatten(2).transpose(1, 2)

    def encode_target(self, batch: dict) -> torch.Tensor:
        _check("coord_cube", batch["coord_cube"], (self.side**3, 3))
        return batch["coord_cube"].float() / self.scene_scale

    def loss_mask(self, batch: dict) -> None:
        return None

    def decode(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, G^3, 3)`` sample -> scene-space points."""
        return x * self.scene_scale

    def decode_pose(self, x: torch.Tensor) -> list[Sim3]:
        dst = self.decode(x).detach().double().cpu().numpy()
        src = np.broadcast_to(self.centres.double().cpu().numpy(), dst.shape)
        fit = umeyama(src, dst)
        return [Sim3(s, r, t) for s, r, t in zip(fit.scale, fit.rotation, fit.translation)]


LAYOUT_STREAMS = {"ccm": CCMLayout, "raw": RawLayout, "coord_cube": CoordCubeLayout}
"""``LayoutConfig.kind`` -> stream class."""

LayoutStream = CCMLayout | RawLayout | CoordCubeLayout

__all__ = [
    "LAYOUT_STREAMS",
    "AdaLNFinal",
    "CCMLayout",
    "CoordCubeLayout",
    "LayoutStream",
    "RawLayout",
    "normalized_point_map",
]
