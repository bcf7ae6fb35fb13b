"""Image encoders: DINOv2 (``transformers.Dinov2Model``, weights from a local folder only) and a
small trainable conv encoder for the ``tiny`` preset, behind one interface.

Both take ``images (B, 3, H, W)`` with values in ``[0, 1]`` (masks repeated to three channels),
resize them to ``image_size`` and return ``(B, T, C)`` patch tokens, ``T = (image_size / patch)^2``,
``C = hidden_size``, normalised by a parameter-free LayerNorm (as TRELLIS and the release do).
"""

from __future__ import annotations

import os

import torch
import torch.nn.functional as F
from torch import nn

from mirascene.model.config import EncoderConfig

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def resize_images(images: torch.Tensor, size: int) -> torch.Tensor:
    """``(B, C, H, W)`` -> ``(B, C, size, size)``, bilinear with antialiasing (unchanged when
    already that size)."""
    if images.shape[-2:] == (size, size):
        return images
    return F.interpolate(images, size=(size, size), mode="bilinear", antialias=True)


def dinov2_config(config: EncoderConfig):
    """The ``transformers.Dinov2Config`` of ``config`` (ViT-L/14 at 518 px in ``paper``)."""
    from transformers import Dinov2Config

    return Dinov2Config(
        hidden_size=config.hidden_size,
        num_hidden_layers=config.layers,
        num_attention_heads=config.heads,
        image_size=config.image_size,
        patch_size=config.patch_size,
    )


class Dinov2Encoder(nn.Module):
    """DINOv2 patch tokens of the last layer (before the model's final norm, then a plain
    LayerNorm). Built randomly from ``config`` (shapes, meta-device builds, tests); real weights
    come only from :meth:`from_pretrained` on a local folder, never from the network.

    Args:
        config: ``kind == "dinov2"``.
        model: an existing ``transformers.Dinov2Model`` to wrap (its config must agree).
    """

    def __init__(self, config: EncoderConfig, model=None) -> None:
        super().__init__()
        from transformers import Dinov2Model

        self.config = config
        self.model = Dinov2Model(dinov2_config(config)) if model is None else model
        c = self.model.config
        if (c.hidden_size, c.patch_size) != (config.hidden_size, config.patch_size):
            raise ValueError(
                f"DINOv2 weights have hidden_size {c.hidden_size}, patch {c.patch_size}; the "
                f"config asks for {config.hidden_size}, {config.patch_size}"
            )
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), False)

    @classmethod
    def from_pretrained(
        cls, local_dir: str | os.PathLike, config: EncoderConfig | None = None
    ) -> Dinov2Encoder:
        """Load ``transformers`` DINOv2 weights saved in ``local_dir`` (``config.json`` +
        weights, e.g. a downloaded ``facebook/dinov2-large`` snapshot). Never downloads:
        ``local_dir`` must be an existing folder, read with ``local_files_only=True``.
        ``config`` defaults to one read from the folder (its ``image_size``, 518 for the
        released DINOv2 checkpoints)."""
        from transformers import Dinov2Model

        if not os.path.isdir(local_dir):
            raise FileNotFoundError(f"DINOv2 weights folder not found: {local_dir}")
        model = Dinov2Model.from_pretrained(os.fspath(local_dir), local_files_only=True)
        if config is None:
            c = model.config
            config = EncoderConfig(
                kind="dinov2",
                image_size=c.image_size,
                patch_size=c.patch_size,
                hidden_size=c.hidden_size,
                layers=c.num_hidden_layers,
                heads=c.num_attention_heads,
            )
        return cls(config, model)

    @property
    def out_dim(self) -> int:
        return self.config.hidden_size

    @property
    def tokens_per_image(self) -> int:
        return self.config.tokens_per_image

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``images (B, 3, H, W)`` in ``[0, 1]`` -> ``(B, T, C)`` patch tokens."""
        x = (resize_images(images, self.config.image_size) - self.mean) / self.std
        x = x.to(self.model.embeddings.patch_embeddings.projection.weight.dtype)
        hidden = self.model(pixel_values=x, output_hidden_states=True).hidden_states[-1]
        hidden = hidden[:, 1:]  # drop the CLS token
        return F.layer_norm(hidden, hidden.shape[-1:])


class ConvBlock(nn.Module):
    """Pre-norm residual block on a token grid: GroupNorm, SiLU, 3x3 conv, twice."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.norm1 = nn.GroupNorm(1, channels)
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.norm2 = nn.GroupNorm(1, channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv1(F.silu(self.norm1(x)))
        return x + self.conv2(F.silu(self.norm2(h)))


class ConvEncoder(nn.Module):
    """A small trainable encoder: strided patch convolution, ``layers`` residual conv blocks,
    tokens in raster order. Same interface as :class:`Dinov2Encoder`."""

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        self.config = config
        c = config.hidden_size
        self.patch = nn.Conv2d(3, c, config.patch_size, stride=config.patch_size)
        self.blocks = nn.Sequential(*(ConvBlock(c) for _ in range(config.layers)))

    @property
    def out_dim(self) -> int:
        return self.config.hidden_size

    @property
    def tokens_per_image(self) -> int:
        return self.config.tokens_per_image

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``images (B, 3, H, W)`` in ``[0, 1]`` -> ``(B, T, C)`` patch tokens."""
        x = resize_images(images, self.config.image_size) * 2.0 - 1.0
        x = self.blocks(self.patch(x.to(self.patch.weight.dtype)))
        tokens = x.flatten(2).transpose(1, 2)
        return F.layer_norm(tokens, tokens.shape[-1:])


def build_encoder(config: EncoderConfig) -> Dinov2Encoder | ConvEncoder:
    """The encoder ``config.kind`` names, randomly initialised (pretrained DINOv2:
    :meth:`Dinov2Encoder.from_pretrained`)."""
    if config.kind == "dinov2":
        return Dinov2Encoder(config)
    return ConvEncoder(config)


__all__ = ["ConvEncoder", "Dinov2Encoder", "build_encoder", "dinov2_config", "resize_images"]
