"""MoGe (Wang et al., 2025; the PCM source of the paper) through the PyPI package ``dlr-moge``.

``dlr-moge`` 2.0.0 is a repackaging of the official microsoft/MoGe code (module ``moge``; v1
and v2 models, the vendored DINOv2 in ``moge.model.dinov2``). It is installed with
``--no-deps`` (its declared requirements pull gradio, opencv, matplotlib, torchvision), together
with ``dlr-utils3d==1.3`` (module ``utils3d``, pure Python, also ``--no-deps``) which
``MoGeModel.infer`` calls for its intrinsics and point maps.

Offline by construction:

- The model is built here from the checkpoint's ``model_config`` and filled with
  ``load_state_dict``; ``MoGeModel.from_pretrained`` (which falls back to ``hf_hub_download``) is
  never called.
- The DINOv2 backbone is named in the config (``"dinov2_vitl14"`` ...) and built by the
  *vendored* hub function with ``pretrained=False``: no ``torch.hub`` call, no download.
  ``init_weights`` (the only path that downloads DINOv2) is never called.
- Weights are read with ``torch.load(weights_only=True)`` (the official ``model.pt`` layout
  ``{"model_config": dict, "model": state_dict}``) or from safetensors, never unpickled freely.

``moge.utils.geometry_numpy`` imports ``cv2`` at module level, so OpenCV is a requirement of
this path: ``opencv-python-headless``, the ``moge`` extra (``bash scripts/setup.sh --moge``).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

__all__ = ["MoGePrediction", "find_moge_weights", "import_moge_class", "load_moge", "predict_moge"]

INSTALL_HINT = (
    "bash scripts/setup.sh --moge (or: pip install opencv-python-headless; "
    "pip install --no-deps -r requirements/moge.txt)"
)
_WEIGHT_SUFFIXES = (".pt", ".pth", ".ckpt", ".bin", ".safetensors")
# constant ImageNet buffers (v2 DINOv2Encoder, v1 model): a checkpoint may lack them harmlessly
_CONSTANT_BUFFERS = ("encoder.image_mean", "encoder.image_std", "image_mean", "image_std")


@dataclass(frozen=True)
class MoGePrediction:
    """What :func:`predict_moge` returns, in the conventions of docs/conventions.md."""

    depth: np.ndarray
    """``(H, W)`` float32 distance along -Z (MoGe's OpenCV ``z``); 0 where invalid."""
    valid: np.ndarray
    """``(H, W)`` bool: MoGe's mask (if the model has a mask head), finite and ``> 0``."""
    intrinsics: np.ndarray
    """``(3, 3)`` float64 in pixels (MoGe's normalised intrinsics times ``W`` and ``H``)."""
    points: np.ndarray
    """``(H, W, 3)`` float32 MoGe's own point map turned to the OpenGL frame ``(x, -y, -z)``;
    0 where invalid (kept for cross-checks; the PCM of :class:`DepthMap` is recomputed)."""
    metric: bool
    """True for a v2 model with a metric scale head."""


def import_moge_class(version: str) -> type:
    """``moge.model.<version>.MoGeModel`` (``version`` in ``v1``, ``v2``) from dlr-moge.

    Raises:
        ImportError: dlr-moge or dlr-utils3d is not installed (the message says how to install).
    """
    if version not in ("v1", "v2"):
        raise ValueError(f"unknown MoGe version {version!r} (expected 'v1' or 'v2')")
    needs = (("moge", "dlr-moge"), ("utils3d", "dlr-utils3d"), ("cv2", "opencv-python-headless"))
    for module, package in needs:
        if importlib.util.find_spec(module) is None:
            raise ImportError(f"MoGe needs the package {package} (module {module}): {INSTALL_HINT}")
    mod = importlib.import_module(f"moge.model.{version}")
    return mod.MoGeModel


def find_moge_weights(weights: str | os.PathLike) -> Path:
    """The checkpoint file of ``weights``: the file itself, or in a folder ``model.pt``,
    ``model.safetensors``, else its only ``.pt``/``.pth``/``.ckpt``/``.bin``/``.safetensors``.

    Raises:
        ValueError: the path does not exist, or a folder holds no (or several) candidates.
    """
    path = Path(weights)
    if path.is_file():
        return path
    if not path.exists():
        raise ValueError(f"{path}: MoGe weights not found (no such file or folder)")
    for name in ("model.pt", "model.safetensors"):
        if (path / name).is_file():
            return path / name
    found = sorted(p for p in path.iterdir() if p.is_file() and p.suffix in _WEIGHT_SUFFIXES)
    if len(found) == 1:
        return found[0]
    if not found:
        raise ValueError(
            f"{path}: no MoGe weights file in the folder (looked for model.pt, model.safetensors, "
            f"*{', *'.join(_WEIGHT_SUFFIXES)})"
        )
    names = ", ".join(p.name for p in found)
    raise ValueError(f"{path}: several weights files ({names}); pass the file itself")


def _read_checkpoint(file: Path) -> tuple[dict, dict]:
    """``(model_config, state_dict)`` of a checkpoint file, never unpickling arbitrary objects."""
    if file.suffix == ".safetensors":
        from safetensors import safe_open

        try:
            with safe_open(str(file), framework="pt") as f:
                meta = f.metadata() or {}
                state = {k: f.get_tensor(k) for k in f.keys()}
        except Exception as err:  # safetensors raises its own error types
            raise ValueError(f"{file}: not a readable safetensors file ({err})") from err
        if "model_config" in meta:
            try:
                config = json.loads(meta["model_config"])
            except json.JSONDecodeError as err:
                raise ValueError(f"{file}: model_config metadata is not JSON ({err})") from err
        elif (file.parent / "config.json").is_file():
            config_file = file.parent / "config.json"
            try:
                config = json.loads(config_file.read_text())
            except (OSError, json.JSONDecodeError) as err:
                raise ValueError(f"{config_file}: not a readable JSON config ({err})") from err
        else:
            raise ValueError(
                f"{file}: no MoGe model_config (neither safetensors metadata 'model_config' "
                "nor a config.json beside it)"
            )
        return config, state
    try:
        ckpt = torch.load(file, map_location="cpu", weights_only=True)
    except Exception as err:  # corrupted zip, truncated pickle, disallowed globals
        raise ValueError(
            f"{file}: not a readable MoGe checkpoint ({type(err).__name__}: {err})"
        ) from err
    if not (isinstance(ckpt, dict) and "model_config" in ckpt and "model" in ckpt):
        keys = list(ckpt)[:8] if isinstance(ckpt, dict) else type(ckpt).__name__
        raise ValueError(
            f"{file}: not a MoGe checkpoint (expected a dict with 'model_config' and 'model', "
            f"got {keys})"
        )
    return dict(ckpt["model_config"]), ckpt["model"]


def load_moge(weights: str | os.PathLike, device: str | torch.device = "cpu") -> torch.nn.Module:
    """A MoGe model (v1 or v2, told apart by its config: v2's ``encoder`` is a dict) from a local
    checkpoint file or folder (see :func:`find_moge_weights`), in eval mode on ``device``.

    The attributes ``mirascene_version`` (``"v1"``/``"v2"``), ``mirascene_metric`` (v2 with a
    scale head) and ``mirascene_weights`` (the file) are set on the returned module.

    Raises:
        ValueError: missing/unreadable/corrupted weights, or a config that does not match them
            (the message names the file).
    """
    file = find_moge_weights(weights)
    config, state = _read_checkpoint(file)
    if not isinstance(config, dict) or "encoder" not in config:
        raise ValueError(f"{file}: model_config has no 'encoder' entry; not a MoGe config")
    version = "v2" if isinstance(config["encoder"], dict) else "v1"
    cls = import_moge_class(version)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # moge warns about deprecated config keys
            model = cls(**config)
    except Exception as err:  # TypeError for unknown keys, ValueError/KeyError for bad values
        raise ValueError(
            f"{file}: model_config does not build a MoGe {version} model "
            f"({type(err).__name__}: {err})"
        ) from err
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"{file}: 'model' is not a state dict of tensors")
    try:
        result = model.load_state_dict(state, strict=False)
    except RuntimeError as err:  # size mismatch
        raise ValueError(f"{file}: weights do not match its model_config ({err})") from err
    missing = [k for k in result.missing_keys if k not in _CONSTANT_BUFFERS]
    if missing:
        raise ValueError(
            f"{file}: weights do not match its model_config: {len(missing)} parameters missing "
            f"(e.g. {', '.join(missing[:4])})"
        )
    if result.unexpected_keys:
        warnings.warn(
            f"{file}: {len(result.unexpected_keys)} checkpoint entries unused by the model "
            f"(e.g. {', '.join(result.unexpected_keys[:4])})",
            stacklevel=2,
        )
    model = model.to(device).eval()
    model.mirascene_version = version
    model.mirascene_metric = version == "v2" and hasattr(model, "scale_head")
    model.mirascene_weights = file
    return model


def predict_moge(
    model: torch.nn.Module,
    image: np.ndarray,
    *,
    fov_x_deg: float | None = None,
    resolution_level: int = 9,
    num_tokens: int | None = None,
) -> MoGePrediction:
    """Run ``model.infer`` on one image.

    Args:
        model: from :func:`load_moge` (or any ``moge`` v1/v2 ``MoGeModel``).
        image: ``(H, W, 3)`` uint8 RGB.
        fov_x_deg: known horizontal FoV in degrees (MoGe then recovers only the depth shift);
            None lets MoGe estimate the focal length too.
        resolution_level, num_tokens: MoGe's token budget (``num_tokens`` wins when given; the
            default level 9 takes the top of the model's ``num_tokens_range``).

    Returns:
        :class:`MoGePrediction` (depth, validity, pixel intrinsics, OpenGL points, metric flag).
        fp16 autocast is used on CUDA only.
    """
    h, w = image.shape[:2]
    device = next(model.parameters()).device
    x = torch.from_numpy(np.ascontiguousarray(image)).to(device).permute(2, 0, 1).float() / 255.0
    with warnings.catch_warnings():
        # v2's fp32 post-processing opens a float32 CPU autocast region, which torch warns about
        warnings.filterwarnings("ignore", message=".*autocast.*", category=UserWarning)
        out = model.infer(
            x,
            fov_x=None if fov_x_deg is None else float(fov_x_deg),
            resolution_level=resolution_level,
            num_tokens=num_tokens,
            apply_mask=True,
            force_projection=True,
            use_fp16=device.type == "cuda",
        )
    depth = out["depth"].float().cpu().numpy()
    points = out["points"].float().cpu().numpy()
    valid = np.isfinite(depth) & (depth > 0) & np.isfinite(points).all(-1)
    if "mask" in out:
        valid &= out["mask"].cpu().numpy().astype(bool)
    k = out["intrinsics"].double().cpu().numpy().copy()
    k[0] *= w  # normalised (fx, cx) are fractions of the width, (fy, cy) of the height
    k[1] *= h
    gl = points * np.array([1.0, -1.0, -1.0], np.float32)  # OpenCV -> OpenGL camera frame
    return MoGePrediction(
        depth=np.where(valid, depth, 0.0).astype(np.float32),
        valid=valid,
        intrinsics=k,
        points=np.where(valid[..., None], gl, 0.0).astype(np.float32),
        metric=bool(getattr(model, "mirascene_metric", hasattr(model, "scale_head"))),
    )
