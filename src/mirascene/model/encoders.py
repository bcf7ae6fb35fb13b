"""Image encoders: DINOv2 (``transformers.Dinov2Model``, weights from a local folder only) and a
small trainable conv encoder for the ``tiny`` preset, behind one interface.

Pretrained DINOv2 weights come from a local ``transformers`` folder (``config.json`` +
``model.safetensors``): :meth:`Dinov2Encoder.from_pretrained` wraps one,
:func:`load_dinov2_weights` copies one into an encoder or ``CoGenModel`` built from a config, and
:func:`use_dinov2_weights` makes every ``dinov2`` encoder built inside it load one (``mira-scene
train --dinov2 DIR``). A trained model's ``model.safetensors`` holds the encoder's weights, so
inference needs no folder.

Both take ``images (B, 3, H, W)`` with values in ``[0, 1]`` (masks repeated to three channels),
resize them to ``image_size`` and return ``(B, T, C)`` patch tokens, ``T = (image_size / patch)^2``,
``C = hidden_size``, normalised by a parameter-free LayerNorm (as TRELLIS and the release do).
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import os
from collections.abc import Iterator
from pathlib import Path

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


DINOV2_WEIGHTS_FILE = "model.safetensors"
"""The weights file of a DINOv2 folder (``Dinov2Model.save_pretrained``; only safetensors is
read, nothing is unpickled)."""

_ENCODER_FIELDS = (
    ("hidden_size", "hidden_size"),
    ("layers", "num_hidden_layers"),
    ("heads", "num_attention_heads"),
    ("patch_size", "patch_size"),
    ("image_size", "image_size"),
)
"""``(EncoderConfig field, Dinov2Config field)`` pairs a weights folder must match
(``image_size`` fixes the number of position embeddings, ``(image_size / patch)^2 + 1``)."""

_FIXED_FIELDS = ("mlp_ratio", "use_swiglu_ffn", "hidden_act", "layer_norm_eps", "qkv_bias")
"""Dinov2Config fields :func:`dinov2_config` leaves at their defaults (ViT-S/B/L); a folder
with other values (e.g. ViT-g's SwiGLU) does not fit the model the config builds."""

_OPTIONAL_KEYS = ("embeddings.mask_token",)
"""Weights a folder may lack: the mask token is unused without ``bool_masked_pos``."""

_DINOV2_WEIGHTS: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "dinov2_weights", default=None
)


def read_dinov2_config(folder: str | os.PathLike):
    """The ``transformers.Dinov2Config`` of a local DINOv2 folder (``config.json`` with
    ``model_type`` ``dinov2`` + ``model.safetensors``, as ``Dinov2Model.save_pretrained``
    writes them, e.g. a ``facebook/dinov2-large`` snapshot). Read with ``local_files_only``;
    a missing folder or file, or another model's folder, is a ValueError naming it."""
    from transformers import Dinov2Config

    path = Path(folder)
    if not path.is_dir():
        raise ValueError(f"DINOv2 weights folder {path} does not exist")
    for name in ("config.json", DINOV2_WEIGHTS_FILE):
        if not (path / name).is_file():
            raise ValueError(f"DINOv2 weights folder {path} has no {name}")
    try:
        model_type = json.loads((path / "config.json").read_text()).get("model_type")
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError) as err:
        raise ValueError(f"DINOv2 config {path / 'config.json'} is unreadable: {err}") from None
    if model_type != "dinov2":
        raise ValueError(
            f"{path / 'config.json'} describes a {model_type!r} model, not a 'dinov2' one"
        )
    return Dinov2Config.from_pretrained(os.fspath(path), local_files_only=True)


def encoder_config_of(folder_config) -> EncoderConfig:
    """The frozen ``dinov2`` :class:`EncoderConfig` a ``Dinov2Config`` describes."""
    return EncoderConfig(
        kind="dinov2",
        image_size=folder_config.image_size,
        patch_size=folder_config.patch_size,
        hidden_size=folder_config.hidden_size,
        layers=folder_config.num_hidden_layers,
        heads=folder_config.num_attention_heads,
    )


def check_dinov2_folder(config: EncoderConfig, folder: str | os.PathLike):
    """Check that the DINOv2 folder ``folder`` fits ``config`` and return its
    ``Dinov2Config``. ValueError naming the folder when it is missing or unreadable, when
    ``config.kind`` is not ``dinov2``, or naming every mismatched field (hidden size, layers,
    heads, patch size, image size, and the architecture fields :func:`dinov2_config` fixes)."""
    if config.kind != "dinov2":
        raise ValueError(
            f"DINOv2 weights {folder} need encoder kind 'dinov2'; the config has {config.kind!r}"
        )
    folder_config = read_dinov2_config(folder)
    expected = dinov2_config(config)
    pairs = [(o if o == t else f"{o} ({t})", t) for o, t in _ENCODER_FIELDS]
    pairs += [(name, name) for name in _FIXED_FIELDS]
    wrong = [
        f"{label}: folder {getattr(folder_config, name)!r}, model {getattr(expected, name)!r}"
        for label, name in pairs
        if getattr(folder_config, name) != getattr(expected, name)
    ]
    if wrong:
        raise ValueError(f"DINOv2 weights {folder} do not fit the encoder: {'; '.join(wrong)}")
    return folder_config


def _load_dinov2_model(folder: str | os.PathLike):
    """``Dinov2Model.from_pretrained(folder)`` from local safetensors only, float32; a folder
    lacking weights (other than :data:`_OPTIONAL_KEYS`) is a ValueError naming them."""
    from transformers import Dinov2Model

    model, info = Dinov2Model.from_pretrained(
        os.fspath(folder),
        local_files_only=True,
        use_safetensors=True,
        output_loading_info=True,
    )
    missing = sorted(set(info["missing_keys"]) - set(_OPTIONAL_KEYS))
    bad = missing + sorted(str(k) for k in info.get("mismatched_keys", ()))
    if bad:
        raise ValueError(f"DINOv2 weights {folder} lack or mis-shape {', '.join(bad[:5])}")
    return model.float()


def load_dinov2_weights(target: nn.Module, folder: str | os.PathLike) -> Dinov2Encoder:
    """Copy the pretrained DINOv2 weights in ``folder`` into ``target`` (a
    :class:`Dinov2Encoder`, or a model holding one as ``.encoder``, e.g. a ``CoGenModel``) and
    return that encoder. The folder must fit the encoder's config (:func:`check_dinov2_folder`);
    parameters keep their device, dtype and ``requires_grad``. Never downloads."""
    encoder = target if isinstance(target, Dinov2Encoder) else getattr(target, "encoder", None)
    if not isinstance(encoder, Dinov2Encoder):
        kind = type(encoder).__name__ if encoder is not None else type(target).__name__
        raise ValueError(f"DINOv2 weights {folder} need a Dinov2Encoder; the model has {kind}")
    check_dinov2_folder(encoder.config, folder)
    state = _load_dinov2_model(folder).state_dict()
    own = encoder.model.state_dict()
    for key in _OPTIONAL_KEYS:
        if key in own and key not in state:
            state[key] = own[key]
    with torch.no_grad():
        encoder.model.load_state_dict(state, strict=True)
    return encoder


@contextlib.contextmanager
def use_dinov2_weights(folder: str | os.PathLike | None) -> Iterator[None]:
    """While active, :func:`build_encoder` (so ``CoGenModel(config)``) loads every ``dinov2``
    encoder it builds from ``folder`` (:func:`load_dinov2_weights`); ``None`` does nothing.
    This is how ``mira-scene train --dinov2 DIR`` reaches the model the training loop builds."""
    token = _DINOV2_WEIGHTS.set(None if folder is None else os.fspath(folder))
    try:
        yield
    finally:
        _DINOV2_WEIGHTS.reset(token)


class ImageEncoder(nn.Module):
    """What the model reads of an image encoder built from an :class:`EncoderConfig`: its token
    width and count (``forward``: ``images (B, 3, H, W)`` in ``[0, 1]`` -> ``(B, T, C)``)."""

    config: EncoderConfig

    @property
    def out_dim(self) -> int:
        return self.config.hidden_size

    @property
    def tokens_per_image(self) -> int:
        return self.config.tokens_per_image


class Dinov2Encoder(ImageEncoder):
    """DINOv2 patch tokens of the last layer (before the model's final norm, then a plain
    LayerNorm). Built randomly from ``config`` (shapes, meta-device builds, tests); real weights
    come only from a local folder (:meth:`from_pretrained`, :func:`load_dinov2_weights`), never
    from the network.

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
        """Load ``transformers`` DINOv2 weights saved in ``local_dir`` (see
        :func:`read_dinov2_config`). Never downloads. ``config`` defaults to the one the folder
        describes (:func:`encoder_config_of`); a given ``config`` must match the folder
        (:func:`check_dinov2_folder`)."""
        folder_config = read_dinov2_config(local_dir)
        if config is None:
            config = encoder_config_of(folder_config)
        check_dinov2_folder(config, local_dir)
        return cls(config, _load_dinov2_model(local_dir))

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


class ConvEncoder(ImageEncoder):
    """A small trainable encoder: strided patch convolution, ``layers`` residual conv blocks,
    tokens in raster order. Same interface as :class:`Dinov2Encoder`."""

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        self.config = config
        c = config.hidden_size
        self.patch = nn.Conv2d(3, c, config.patch_size, stride=config.patch_size)
        self.blocks = nn.Sequential(*(ConvBlock(c) for _ in range(config.layers)))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``images (B, 3, H, W)`` in ``[0, 1]`` -> ``(B, T, C)`` patch tokens."""
        x = resize_images(images, self.config.image_size) * 2.0 - 1.0
        x = self.blocks(self.patch(x.to(self.patch.weight.dtype)))
        tokens = x.flatten(2).transpose(1, 2)
        return F.layer_norm(tokens, tokens.shape[-1:])


def build_encoder(config: EncoderConfig) -> Dinov2Encoder | ConvEncoder:
    """The encoder ``config.kind`` names, randomly initialised; inside
    :func:`use_dinov2_weights` a ``dinov2`` encoder gets that folder's weights instead."""
    if config.kind == "dinov2":
        encoder = Dinov2Encoder(config)
        folder = _DINOV2_WEIGHTS.get()
        if folder is not None:
            load_dinov2_weights(encoder, folder)
        return encoder
    return ConvEncoder(config)


__all__ = [
    "DINOV2_WEIGHTS_FILE",
    "ConvEncoder",
    "Dinov2Encoder",
    "ImageEncoder",
    "build_encoder",
    "check_dinov2_folder",
    "dinov2_config",
    "encoder_config_of",
    "load_dinov2_weights",
    "read_dinov2_config",
    "resize_images",
    "use_dinov2_weights",
]
