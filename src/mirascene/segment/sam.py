"""SAM (Kirillov et al., 2023) as a segmenter, through ``transformers`` (``SamModel``,
``SamProcessor``), from a local weights folder only (``save_pretrained`` layout: ``config.json``,
``model.safetensors``, the processor's config); nothing is ever downloaded.

The automatic masks, as SAM's automatic mask generator makes them:

    image -> embeddings (once)
      -> prompts        a points_per_side^2 grid of single foreground points at the cell centres
      -> decode         3 masks per prompt (multimask), their logits upscaled to the image size,
                        with the predicted IoU
      -> filter         predicted IoU >= iou_threshold, stability >= stability_threshold (IoU of
                        logits > +offset and > -offset), area in [min_area, max_area] of the image
      -> NMS            greedy by predicted IoU: drop a mask of IoU > nms_iou with a kept one
      -> disjoint       each pixel to the best kept mask covering it; masks under min_area dropped

Scores are the predicted IoUs. The depth is not used (its size is checked).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from mirascene.depth import DepthMap
from mirascene.segment.config import SamConfig
from mirascene.segment.types import Segmentation

_CONFIGS = ("config.json", "preprocessor_config.json", "processor_config.json")


class SamSegmenter:
    """``SamSegmenter(weights_dir, config)(image, depth) -> Segmentation`` (module docstring).

    Raises:
        ValueError: one line naming ``weights_dir`` when it is missing, holds no SAM
            ``config.json`` / safetensors weights, or cannot be loaded.
    """

    method = "sam"

    def __init__(self, weights: str | Path, config: SamConfig | None = None) -> None:
        self.weights, self.config = Path(weights), config or SamConfig()
        self.model, self.processor = load_sam(self.weights, self.config.device)
        self._fingerprint = "sam:" + _folder_digest(self.weights)

    def fingerprint(self) -> str:
        return self._fingerprint + repr(self.config)

    def __call__(self, image: np.ndarray, depth: DepthMap | None = None) -> Segmentation:
        import torch

        image = np.asarray(image, np.uint8)
        h, w = image.shape[:2]
        if depth is not None and depth.depth.shape != (h, w):
            raise ValueError(f"depth is {depth.depth.shape}, image is {(h, w)}")
        cfg = self.config
        points = grid_points(cfg.points_per_side, h, w)
        inputs = self.processor(
            images=image, input_points=[points[:, None].tolist()], return_tensors="pt"
        )
        device = torch.device(cfg.device)
        masks, scores = [], []
        with torch.no_grad():
            embeddings = self.model.get_image_embeddings(inputs["pixel_values"].to(device))
            prompts = inputs["input_points"].to(device)  # (1, N, 1, 2) in the model's frame
            for start in range(0, prompts.shape[1], cfg.points_per_batch):
                out = self.model(
                    image_embeddings=embeddings,
                    input_points=prompts[:, start : start + cfg.points_per_batch],
                    multimask_output=True,
                )
                logits = self.processor.image_processor.post_process_masks(
                    out.pred_masks.cpu(),
                    inputs["original_sizes"],
                    inputs["reshaped_input_sizes"],
                    binarize=False,
                )[0]  # (b, 3, H, W)
                m, s = _filter(logits.reshape(-1, h, w), out.iou_scores.cpu().reshape(-1), cfg)
                masks.append(m)
                scores.append(s)
        masks = np.concatenate(masks) if masks else np.zeros((0, h, w), bool)
        scores = np.concatenate(scores) if scores else np.zeros(0)
        keep = mask_nms(masks, scores, cfg.nms_iou)
        masks, scores = disjoint(masks[keep], scores[keep], cfg.min_area * h * w)
        return Segmentation(masks, scores, self.method)


def load_sam(weights: Path, device: str = "cpu"):
    """``(SamModel, SamProcessor)`` from the local folder ``weights`` (safetensors only)."""
    weights = Path(weights)
    if not weights.is_dir():
        raise ValueError(f"{weights}: missing (no SAM weights folder; give --sam-weights DIR)")
    if not (weights / "config.json").is_file() or not any(weights.glob("*.safetensors")):
        raise ValueError(
            f"{weights}: not a SAM weights folder (expected config.json and *.safetensors, "
            "as SamModel.save_pretrained writes them)"
        )
    from transformers import SamModel, SamProcessor
    from transformers.utils import logging

    logging.disable_progress_bar()
    try:
        model = SamModel.from_pretrained(weights, local_files_only=True, use_safetensors=True)
        processor = SamProcessor.from_pretrained(weights, local_files_only=True)
    except (OSError, ValueError, KeyError, TypeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"{weights}: cannot load SAM ({first})") from err
    return model.to(device).eval(), processor


def grid_points(per_side: int, height: int, width: int) -> np.ndarray:
    """``(per_side^2, 2)`` pixel coordinates ``(u, v)`` of the centres of a ``per_side x
    per_side`` grid of cells over a ``height x width`` image, row by row."""
    c = (np.arange(per_side) + 0.5) / per_side
    v, u = np.meshgrid(c * height, c * width, indexing="ij")
    return np.stack([u.ravel(), v.ravel()], axis=1)


def stability_score(logits, offset: float):
    """``|logits > offset| / |logits > -offset|`` per mask (``(M, H, W)`` -> ``(M,)``): the IoU of
    the mask thresholded a little above and a little below 0 (1 for an empty mask)."""
    hi = (logits > offset).flatten(1).sum(1).float()
    lo = (logits > -offset).flatten(1).sum(1).float()
    return (hi / lo.clamp(min=1)).where(lo > 0, lo.new_ones(()))


def mask_nms(masks: np.ndarray, scores: np.ndarray, iou: float) -> np.ndarray:
    """Indices (best first) kept by greedy NMS of ``(M, H, W)`` masks by ``scores``: a mask is
    dropped when its IoU with an already kept one exceeds ``iou``."""
    order = np.argsort(-np.asarray(scores), kind="stable")
    masks = np.asarray(masks, bool)
    flat = masks.reshape(len(masks), int(np.prod(masks.shape[1:]))).astype(np.float32)
    area = flat.sum(1)
    keep: list[int] = []
    for i in order:
        if keep:
            inter = flat[keep] @ flat[i]
            union = area[keep] + area[i] - inter
            if (inter / np.maximum(union, 1) > iou).any():
                continue
        keep.append(int(i))
    return np.array(keep, dtype=np.int64)


def disjoint(masks: np.ndarray, scores: np.ndarray, min_pixels: float):
    """``(masks, scores)``, each pixel given to the first (best) mask holding it, masks left
    with fewer than ``min_pixels`` pixels (or none) dropped; order kept."""
    taken = np.zeros(masks.shape[1:], bool)
    out, kept = [], []
    for m, s in zip(np.asarray(masks, bool), scores):
        m = m & ~taken
        if m.sum() >= max(min_pixels, 1):
            out.append(m)
            kept.append(float(s))
            taken |= m
    if not out:
        return np.zeros((0, *masks.shape[1:]), bool), np.zeros(0)
    return np.stack(out), np.array(kept)


def _filter(logits, iou, cfg: SamConfig) -> tuple[np.ndarray, np.ndarray]:
    """The masks ``logits > 0`` of ``(M, H, W)`` logits that pass the IoU, stability and area
    filters, with their predicted IoUs."""
    h, w = logits.shape[1:]
    binary = logits > 0
    area = binary.flatten(1).sum(1).float()
    ok = (iou >= cfg.iou_threshold) & (
        stability_score(logits, cfg.stability_offset) >= cfg.stability_threshold
    )
    ok &= (area >= cfg.min_area * h * w) & (area <= cfg.max_area * h * w) & (area > 0)
    return binary[ok].numpy(), iou[ok].double().numpy()


def _folder_digest(folder: Path) -> str:
    """SHA-256 over the configs and safetensors weights of ``folder`` (names and bytes)."""
    h = hashlib.sha256()
    files = [folder / n for n in _CONFIGS] + sorted(folder.glob("*.safetensors"))
    for path in files:
        if path.is_file():
            h.update(path.name.encode())
            with open(path, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
    return h.hexdigest()


__all__ = ["SamSegmenter", "disjoint", "grid_points", "load_sam", "mask_nms", "stability_score"]
