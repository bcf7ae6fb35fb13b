"""Monocular depth models behind the :class:`DepthMap` interface: one entry point,
:func:`estimate_depth`, for MoGe (``dlr-moge``) and Depth Anything (``transformers``).

Weights are only ever read from a local path; nothing is downloaded.

What each model gives and what is done with it:

- **MoGe v2 with a scale head** (e.g. ``moge-2-vitl-normal``): metric depth and, unless a camera
  is given, its own estimate of the intrinsics. ``metric=True``.
- **MoGe v1 / v2 without a scale head**: depth up to an unknown scale (MoGe resolves the shift
  itself). ``metric=False``; with a ``reference`` it is fitted as ``a d + b`` to the reference
  depth (:func:`~mirascene.depth.scale_shift.fit_scale_shift`) and becomes metric.
- **Depth Anything, relative** (``depth_estimation_type == "relative"`` in ``config.json``, the
  default checkpoints): an affine-invariant *disparity* ``p``. Without a reference the returned
  depth is ``1 / p`` (``metric=False``: known only up to an affine map of its inverse); with a
  reference, ``a p + b`` is fitted to the reference's inverse depth (the MiDaS / Depth Anything
  protocol, in disparity space) and the depth is ``1 / (a p + b)``, ``metric=True``.
- **Depth Anything, metric** (``depth_estimation_type == "metric"``, the ``-Metric-``
  checkpoints): depth in metres, ``metric=True``; a reference is not used for alignment.

The camera: ``intrinsics`` or ``fov_deg`` when given, else the reference's camera, else MoGe's
own estimate; Depth Anything predicts no camera and needs one of the three. A known camera is
passed to MoGe as its horizontal FoV (MoGe assumes a centred principal point and ``fx = fy``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mirascene.depth.files import DepthMap, make_camera
from mirascene.depth.scale_shift import ScaleShift, fit_scale_shift
from mirascene.geometry.types import PinholeCamera

__all__ = ["KINDS", "align_to_reference", "clear_model_cache", "estimate_depth", "load_model"]

KINDS = ("moge", "depth-anything")
_CACHE: dict[tuple, object] = {}
_CACHE_SIZE = 2


def _signature(path: Path) -> tuple:
    """Names, sizes and modification times under ``path``: a changed file reloads the model."""
    files = [path] if path.is_file() else sorted(p for p in path.iterdir() if p.is_file())
    return tuple((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in files)


def load_model(kind: str, weights: str | os.PathLike, device: str = "cpu"):
    """The model of ``kind`` from the local ``weights`` on ``device``, cached (the last two
    loaded are kept; a changed weights file is reloaded).

    Returns:
        ``moge``: the ``MoGeModel``; ``depth-anything``: ``(model, Preprocessing)``.

    Raises:
        ValueError: unknown kind, or the loader's error naming the path.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown monocular model {kind!r} (expected one of {', '.join(KINDS)})")
    path = Path(weights)
    if not path.exists():
        raise ValueError(f"{path}: {kind} weights not found (no such file or folder)")
    key = (kind, str(path.resolve()), _signature(path), str(device))
    if key in _CACHE:
        return _CACHE[key]
    if kind == "moge":
        from mirascene.depth.moge import load_moge

        model = load_moge(path, device)
    else:
        from mirascene.depth.depth_anything import load_depth_anything

        model = load_depth_anything(path, device)
    while len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = model
    return model


def clear_model_cache() -> None:
    """Forget the models kept by :func:`load_model`."""
    _CACHE.clear()


def align_to_reference(
    pred: np.ndarray,
    valid: np.ndarray,
    reference: DepthMap,
    *,
    disparity: bool = False,
    trim: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, ScaleShift]:
    """Scale-and-shift alignment of a relative prediction to a (metric) reference depth.

    Args:
        pred: ``(H, W)`` relative depth, or relative disparity when ``disparity`` is True.
        valid: ``(H, W)`` bool, where ``pred`` is usable.
        reference: a :class:`DepthMap` of the same size (e.g. sparse sensor depth); its valid
            pixels are the targets.
        disparity: fit ``a p + b ~ 1 / d_ref`` (inverse depth, for Depth Anything) instead of
            ``a p + b ~ d_ref``.
        trim: passed to :func:`fit_scale_shift` (fraction of worst residuals refitted without).

    Returns:
        ``(depth (H, W) float32, valid (H, W) bool, ScaleShift)``: the aligned depth (0 where
        invalid, also where the aligned value is ``<= 0``) and the fitted ``(a, b)``.

    Raises:
        ValueError: a size mismatch, too few overlapping pixels, or a fitted ``a <= 0``.
    """
    pred = np.asarray(pred, np.float64)
    if reference.depth.shape != pred.shape:
        raise ValueError(
            f"reference depth {reference.source} is {reference.depth.shape}, "
            f"the image is {pred.shape}"
        )
    both = np.asarray(valid, bool) & reference.valid
    with np.errstate(divide="ignore"):
        target = 1.0 / reference.depth.astype(np.float64) if disparity else reference.depth
    try:
        fit = fit_scale_shift(pred, target, both, trim=trim)
    except ValueError as err:
        raise ValueError(
            f"cannot align to reference {reference.source} on {int(both.sum())} pixels: {err}"
        ) from err
    if not fit.scale > 0:
        raise ValueError(
            f"alignment to reference {reference.source} gave scale {fit.scale:.4g} <= 0: "
            "prediction and reference disagree"
        )
    aligned = fit.apply(pred)
    ok = np.asarray(valid, bool) & np.isfinite(aligned) & (aligned > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = 1.0 / aligned if disparity else aligned
    return np.where(ok, depth, 0.0).astype(np.float32), ok, fit


def _check_image(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}")
    return image


def _camera(
    w: int, h: int, fov_deg, intrinsics, reference: DepthMap | None
) -> PinholeCamera | None:
    if fov_deg is not None or intrinsics is not None:
        return make_camera(w, h, fov_deg, intrinsics)
    if reference is not None:
        cam = reference.camera
        if (cam.width, cam.height) != (w, h):
            raise ValueError(
                f"reference {reference.source} has a {cam.width} x {cam.height} camera, "
                f"the image is {w} x {h}"
            )
        return cam
    return None


def estimate_depth(
    kind: str,
    weights: str | os.PathLike,
    image: np.ndarray,
    *,
    fov_deg: float | None = None,
    intrinsics: np.ndarray | str | os.PathLike | None = None,
    device: str = "cpu",
    reference: DepthMap | None = None,
) -> DepthMap:
    """Depth of one RGB image from a monocular model (see the module docstring for what each
    model predicts and how relative outputs are handled).

    Args:
        kind: ``"moge"`` or ``"depth-anything"``.
        weights: local checkpoint: MoGe a ``.pt``/``.safetensors`` file or a folder holding one;
            Depth Anything a ``save_pretrained`` folder.
        image: ``(H, W, 3)`` uint8 RGB.
        fov_deg: horizontal field of view in degrees, or
        intrinsics: ``(3, 3)`` pixel intrinsics (array or ``.npy``/text file); at most one of
            the two. Neither: the reference's camera, else MoGe's estimate (Depth Anything then
            raises).
        device: torch device of the model (``"cpu"``, ``"cuda"`` ...).
        reference: metric depth of the same image (e.g. sparse sensor depth) to align a
            relative prediction to (:func:`align_to_reference`).

    Returns:
        :class:`DepthMap` ``(H, W)``: depth along -Z (0 where invalid), its valid mask, the
        camera, ``source = "<kind>:<weights>"`` and ``metric`` (False only for an unaligned
        relative prediction). Its ``pcm`` is the unprojection of the depth with that camera.

    Raises:
        ValueError: bad image, camera or reference; missing/corrupted/mismatched weights (the
            message names the path); a prediction without any valid pixel.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown monocular model {kind!r} (expected one of {', '.join(KINDS)})")
    image = _check_image(image)
    h, w = image.shape[:2]
    if reference is not None and not isinstance(reference, DepthMap):
        raise ValueError(f"reference must be a DepthMap, got {type(reference).__name__}")
    camera = _camera(w, h, fov_deg, intrinsics, reference)
    if kind == "depth-anything" and camera is None:
        raise ValueError(
            "Depth Anything predicts no camera: give fov_deg or intrinsics "
            "(or a reference depth map with its camera)"
        )
    model = load_model(kind, weights, device)
    if kind == "moge":
        from mirascene.depth.moge import predict_moge

        fov = None if camera is None else float(np.degrees(camera.fov_x))
        out = predict_moge(model, image, fov_x_deg=fov)
        if camera is None:
            k = out.intrinsics
            if not (np.isfinite(k).all() and k[0, 0] > 0 and k[1, 1] > 0):
                raise ValueError(
                    f"moge:{weights}: MoGe could not estimate the camera (fx = {k[0, 0]:.4g}, "
                    f"fy = {k[1, 1]:.4g}); give fov_deg or intrinsics"
                )
            camera = PinholeCamera(k, w, h)
        depth, valid, metric, disparity = out.depth, out.valid, out.metric, False
        fit_input = depth
    else:
        from mirascene.depth.depth_anything import predict_depth_anything

        net, prep = model
        out = predict_depth_anything(net, image, prep)
        raw = out.raw.astype(np.float64)
        valid = np.isfinite(raw) & (raw > 0)
        metric, disparity = out.metric, not out.metric
        if disparity:
            with np.errstate(divide="ignore"):
                depth = np.where(valid, 1.0 / np.where(valid, raw, 1.0), 0.0)
        else:
            depth = np.where(valid, raw, 0.0)
        fit_input = np.where(valid, raw, 0.0)
    if reference is not None and not metric:
        depth, valid, _ = align_to_reference(fit_input, valid, reference, disparity=disparity)
        metric = bool(reference.metric)
    source = f"{kind}:{weights}"
    if not valid.any():
        raise ValueError(f"{source}: the model predicted no valid depth for this image")
    return DepthMap(
        np.where(valid, depth, 0.0).astype(np.float32), valid, camera, source, bool(metric)
    )
