"""Depth Anything (v1/v2 in the Hugging Face layout) through ``transformers``, local weights only.

A weights folder is what ``save_pretrained`` writes (``config.json`` with ``model_type``
``"depth_anything"``, ``model.safetensors`` or ``pytorch_model.bin``, optionally
``preprocessor_config.json``); it is read with ``from_pretrained(..., local_files_only=True)``,
and ``.bin`` files through transformers' ``torch.load(weights_only=True)``.

What the model predicts is read from the config: ``depth_estimation_type == "relative"`` (the
default checkpoints) gives an affine-invariant *inverse* depth (disparity, ReLU head), ``"metric"``
(the ``-Metric-`` checkpoints) gives depth in metres (``sigmoid * max_depth``).

Preprocessing follows the original Depth Anything transform: RGB in ``[0, 1]``, resized with
the aspect ratio kept so that both sides are at least the target size (518 unless
``preprocessor_config.json`` says otherwise; "lower bound"), each side rounded to a multiple of
the patch size 14 (bicubic), then ImageNet normalisation. The prediction is resized back to
``(H, W)`` bilinearly (pixel centres aligned, ``align_corners=False``).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

__all__ = [
    "DepthAnythingPrediction",
    "Preprocessing",
    "load_depth_anything",
    "predict_depth_anything",
    "preprocess",
]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
_WEIGHT_FILES = ("model.safetensors", "model.safetensors.index.json", "pytorch_model.bin")


@dataclass(frozen=True)
class Preprocessing:
    """Input transform of a checkpoint (from its ``preprocessor_config.json`` if present)."""

    height: int = 518
    width: int = 518
    multiple: int = 14
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD

    def network_size(self, h: int, w: int) -> tuple[int, int]:
        """``(h', w')`` fed to the network for an ``(h, w)`` image: one scale keeps the aspect
        ratio and makes both sides ``>=`` the target, then each side is rounded to a multiple
        (upwards where rounding would go below the target)."""
        scale = max(self.height / h, self.width / w)

        def fit(x: float, target: int) -> int:
            y = round(x / self.multiple) * self.multiple
            return int(y if y >= target else math.ceil(x / self.multiple) * self.multiple)

        return fit(scale * h, self.height), fit(scale * w, self.width)


@dataclass(frozen=True)
class DepthAnythingPrediction:
    """What :func:`predict_depth_anything` returns."""

    raw: np.ndarray
    """``(H, W)`` float32 network output resized to the image: disparity (relative models) or
    depth in metres (metric models)."""
    metric: bool
    """True when ``raw`` is metric depth, False when it is relative disparity."""


def _preprocessing_of(folder: Path) -> Preprocessing:
    file = folder / "preprocessor_config.json"
    if not file.is_file():
        return Preprocessing()
    try:
        cfg = json.loads(file.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{file}: not a readable JSON preprocessor config ({err})") from err
    size = cfg.get("size") or {}
    if isinstance(size, int):
        size = {"height": size, "width": size}
    base = Preprocessing()
    return Preprocessing(
        height=int(size.get("height", size.get("shortest_edge", base.height))),
        width=int(size.get("width", size.get("shortest_edge", base.width))),
        multiple=int(cfg.get("ensure_multiple_of") or base.multiple),
        mean=tuple(cfg.get("image_mean", base.mean)),
        std=tuple(cfg.get("image_std", base.std)),
    )


def load_depth_anything(
    weights: str | os.PathLike, device: str | torch.device = "cpu"
) -> tuple[torch.nn.Module, Preprocessing]:
    """A ``DepthAnythingForDepthEstimation`` from a local folder (or a weights file inside one),
    in eval mode on ``device``, with the preprocessing of that checkpoint.

    Raises:
        ValueError: no such folder, no ``config.json`` or weights file in it, a config of another
            model type, corrupted weights, or weights that do not match the config (missing or
            mis-shaped parameters); the message names the path.
    """
    from transformers import DepthAnythingConfig, DepthAnythingForDepthEstimation

    path = Path(weights)
    folder = path.parent if path.is_file() else path
    if not folder.is_dir():
        raise ValueError(f"{path}: Depth Anything weights not found (no such folder)")
    config_file = folder / "config.json"
    if not config_file.is_file():
        raise ValueError(f"{folder}: no config.json (a Depth Anything folder as save_pretrained)")
    weight_files = [folder / n for n in _WEIGHT_FILES if (folder / n).is_file()]
    if not weight_files:
        raise ValueError(f"{folder}: no weights file (looked for {', '.join(_WEIGHT_FILES)})")
    try:
        raw_cfg = json.loads(config_file.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{config_file}: not a readable JSON config ({err})") from err
    if raw_cfg.get("model_type") != "depth_anything":
        raise ValueError(
            f"{config_file}: model_type is {raw_cfg.get('model_type')!r}, not 'depth_anything'"
        )
    try:
        config = DepthAnythingConfig.from_pretrained(folder, local_files_only=True)
    except Exception as err:
        raise ValueError(f"{config_file}: not a valid Depth Anything config ({err})") from err
    try:
        model, info = DepthAnythingForDepthEstimation.from_pretrained(
            folder, config=config, local_files_only=True, output_loading_info=True
        )
    except Exception as err:  # size mismatch (RuntimeError), corrupted file (various)
        msg = str(err).splitlines()[0] if str(err) else type(err).__name__
        if "mismatch" in msg.lower():
            raise ValueError(f"{folder}: weights do not match config.json ({msg})") from err
        names = ", ".join(str(f) for f in weight_files)
        raise ValueError(f"{names}: cannot load the weights ({type(err).__name__}: {msg})") from err
    missing = sorted(info.get("missing_keys") or [])
    mismatched = sorted(info.get("mismatched_keys") or [])
    if missing or mismatched:
        keys = [str(k) for k in (missing + mismatched)[:4]]
        raise ValueError(
            f"{folder}: weights do not match config.json ({len(missing)} missing, "
            f"{len(mismatched)} mis-shaped parameters, e.g. {', '.join(keys)})"
        )
    model = model.to(device).eval()
    model.mirascene_weights = folder
    return model, _preprocessing_of(folder)


def preprocess(image: np.ndarray, prep: Preprocessing | None = None) -> torch.Tensor:
    """``(H, W, 3)`` uint8 RGB -> ``(1, 3, h', w')`` float32 normalised network input, with
    ``(h', w') = prep.network_size(H, W)`` (multiples of ``prep.multiple``)."""
    prep = prep or Preprocessing()
    h, w = image.shape[:2]
    x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float() / 255.0
    nh, nw = prep.network_size(h, w)
    if (nh, nw) != (h, w):
        x = F.interpolate(x, (nh, nw), mode="bicubic", align_corners=False, antialias=True)
    mean = torch.tensor(prep.mean, dtype=torch.float32).view(1, 3, 1, 1)
    std = torch.tensor(prep.std, dtype=torch.float32).view(1, 3, 1, 1)
    return (x - mean) / std


@torch.inference_mode()
def predict_depth_anything(
    model: torch.nn.Module, image: np.ndarray, prep: Preprocessing | None = None
) -> DepthAnythingPrediction:
    """Run the model on one ``(H, W, 3)`` uint8 RGB image.

    Returns:
        :class:`DepthAnythingPrediction`: ``raw (H, W)`` (disparity or metres, see ``metric``),
        the network output at ``(h', w')`` resized bilinearly to ``(H, W)``.
    """
    h, w = image.shape[:2]
    device = next(model.parameters()).device
    x = preprocess(image, prep).to(device)
    pred = model(pixel_values=x).predicted_depth  # (1, h', w')
    pred = F.interpolate(pred[:, None].float(), (h, w), mode="bilinear", align_corners=False)
    metric = getattr(model.config, "depth_estimation_type", "relative") == "metric"
    return DepthAnythingPrediction(raw=pred[0, 0].cpu().numpy().astype(np.float32), metric=metric)
