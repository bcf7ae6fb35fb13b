"""Contact sheets of cases and samples, and the colour maps of :mod:`mirascene.vis.colors`.

A sheet has one row per item and one column per panel (:data:`PANELS`): the image; the
visible masks coloured by instance over a dimmed copy; depth as colour (near bright, far
dark); and the CCM as RGB ``clip(xyz + 0.5, 0, 1)``, each object composited over a dimmed
image. Each panel is letterboxed into a ``tile x tile`` cell under a one-line caption, so a
sheet of ``n`` rows and ``C`` columns is exactly :func:`sheet_size` pixels.

The depth colour map is a piecewise-linear approximation of matplotlib's *viridis* (nine
anchors, sampled at ``t = 0, 1/8, ..., 1``): perceptually ordered and monotone in luma, so
depth order survives greyscale printing. No matplotlib needed.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from mirascene.formats.atomic import write_bytes_atomic
from mirascene.vis.colors import (
    VIRIDIS_ANCHORS,
    ccm_overlay,
    ccm_to_rgb,
    depth_range,
    depth_to_rgb,
    masks_to_rgb,
    valid_depth,
    viridis,
)

if TYPE_CHECKING:
    from mirascene.geometry.types import Sim3

__all__ = [
    "PANELS",
    "VIRIDIS_ANCHORS",
    "PreviewRow",
    "ccm_from_pcm",
    "ccm_overlay",
    "ccm_to_rgb",
    "contact_sheet",
    "depth_to_rgb",
    "masks_to_rgb",
    "preview_row",
    "sheet_size",
    "viridis",
]

PANELS = ("image", "masks", "depth", "ccm")
"""Panel names, the default columns of a sheet."""
PAD = 4
"""Pixels between cells and around the sheet."""
CAPTION = 14
"""Height of the caption strip above each panel."""
SHEET_BACKGROUND = (24, 24, 24)


@dataclass(frozen=True, eq=False)
class PreviewRow:
    """What one row of a sheet shows; :func:`preview_row` builds it from cases and samples."""

    image: np.ndarray
    """``(H, W, 3)`` uint8."""
    masks: np.ndarray
    """``(K, H, W)`` bool visible masks."""
    depth: np.ndarray | None = None
    """``(h, w)`` depth (any size: panels are scaled), or None."""
    depth_valid: np.ndarray | None = None
    """``(h, w)`` bool; None means finite and ``> 0``."""
    ccm: np.ndarray | None = None
    """``(K', h', w', 3)`` per-object CCMs, or None."""
    ccm_valid: np.ndarray | None = None
    """``(K', h', w')`` bool; None means every finite value."""
    ccm_base: np.ndarray | None = None
    """``(h', w', 3)`` uint8 image under the CCM (default ``image``; a crop for samples)."""
    label: str = ""


def ccm_from_pcm(
    pcm: np.ndarray, masks: np.ndarray, valid: np.ndarray, poses: Sequence[Sim3]
) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth CCMs of the visible pixels, from an exact PCM and the GT poses.

    ``C_k(u) = pose_k^{-1}(P(u))`` where ``masks[k] & valid``; exact when the PCM is the
    rendered ground truth (not for an estimated depth).

    Returns:
        ``ccm (K, H, W, 3)`` float32 (zero where invalid) and ``ccm_valid (K, H, W)`` bool.
    """
    pcm = np.asarray(pcm, dtype=np.float64)
    ok = np.asarray(masks, dtype=bool) & np.asarray(valid, dtype=bool)
    ok &= np.isfinite(pcm).all(axis=-1)
    ccm = np.zeros(ok.shape + (3,), np.float32)
    for k, pose in enumerate(poses):
        ccm[k][ok[k]] = pose.inverse().apply(pcm[ok[k]])
    return ccm, ok


def preview_row(item, label: str | None = None) -> PreviewRow:
    """A sheet row from a :class:`PreviewRow`; a ``CaseData`` (its CCM is the ground truth
    from :func:`ccm_from_pcm` when it has GT objects and ``gt`` depth); a tuple
    ``(CaseData, ccm (K, H, W, 3), ccm_valid (K, H, W))``; or an ``ObjectSample`` (full image
    and mask, crop-space depth and CCM over the crop)."""
    ccm = ccm_valid = None
    if isinstance(item, tuple):
        item, ccm, ccm_valid = item
    if isinstance(item, PreviewRow):
        row = item
    elif hasattr(item, "crop_ccm"):  # ObjectSample
        pcm = np.asarray(item.crop_pcm)
        row = PreviewRow(
            image=item.image,
            masks=np.asarray(item.mask, dtype=bool)[None],
            depth=-pcm[..., 2],
            depth_valid=pcm[..., 2] < 0,
            ccm=np.asarray(item.crop_ccm)[None],
            ccm_valid=np.asarray(item.crop_ccm_valid, dtype=bool)[None],
            ccm_base=item.crop_image,
            label=str(getattr(item, "asset", "")),
        )
    elif hasattr(item, "masks") and hasattr(item, "image"):  # CaseData
        if ccm is None and item.objects is not None and item.pcm is not None:
            if item.depth_source == "gt":
                ccm, ccm_valid = ccm_from_pcm(
                    item.pcm, item.masks, item.valid, [o.pose for o in item.objects]
                )
        row = PreviewRow(item.image, item.masks, item.depth, item.valid, ccm, ccm_valid)
    else:
        raise ValueError(f"cannot preview a {type(item).__name__}")
    if label is not None:
        row = replace(row, label=label)
    return row


def sheet_size(rows: int, columns: int, tile: int) -> tuple[int, int]:
    """``(width, height)`` of a sheet: ``PAD + C (tile + PAD)`` by
    ``PAD + n (CAPTION + tile + PAD)``."""
    return PAD + columns * (tile + PAD), PAD + rows * (CAPTION + tile + PAD)


def contact_sheet(
    items: Sequence,
    path: str | os.PathLike,
    columns: Sequence[str] = PANELS,
    tile: int = 160,
    labels: Sequence[str] | None = None,
) -> np.ndarray:
    """Write a PNG contact sheet of ``items``, one row each (see :func:`preview_row`). Atomic.

    Args:
        items: cases, ``(case, ccm, ccm_valid)`` tuples, samples or :class:`PreviewRow`.
        path: the PNG to write.
        columns: which panels, in order, from :data:`PANELS`.
        tile: side of each panel's cell in pixels.
        labels: one caption per row (default: the row's own label or its index).

    Returns:
        The sheet, ``(height, width, 3)`` uint8 with ``(width, height) = sheet_size(...)``.
    """
    items = list(items)
    if not items:
        raise ValueError(f"{path}: nothing to put on a contact sheet")
    unknown = [c for c in columns if c not in PANELS]
    if unknown or not columns:
        raise ValueError(f"columns must be a non-empty choice of {PANELS}, got {list(columns)}")
    if tile < 16:
        raise ValueError(f"tile must be >= 16 pixels, got {tile}")
    if labels is not None and len(labels) != len(items):
        raise ValueError(f"{len(labels)} labels for {len(items)} items")
    width, height = sheet_size(len(items), len(columns), tile)
    sheet = Image.new("RGB", (width, height), SHEET_BACKGROUND)
    draw, font = ImageDraw.Draw(sheet), ImageFont.load_default()
    for r, item in enumerate(items):
        row = preview_row(item, None if labels is None else labels[r])
        y = PAD + r * (CAPTION + tile + PAD)
        for c, panel in enumerate(columns):
            x = PAD + c * (tile + PAD)
            picture, caption = _panel(row, panel, r)
            if picture is not None:
                _paste_fit(sheet, picture, x, y + CAPTION, tile, smooth=panel == "image")
            draw.text(
                (x + 1, y + 1), _fit_text(draw, font, caption, tile), fill=(230,) * 3, font=font
            )
    out = np.asarray(sheet)
    buf = io.BytesIO()
    sheet.save(buf, format="PNG")
    write_bytes_atomic(path, buf.getvalue())
    return out


def _panel(row: PreviewRow, panel: str, index: int) -> tuple[np.ndarray | None, str]:
    name = row.label or f"#{index}"
    if panel == "image":
        return np.asarray(row.image, dtype=np.uint8), name
    if panel == "masks":
        return masks_to_rgb(row.image, row.masks), f"masks: {len(row.masks)}"
    if panel == "depth":
        if row.depth is None:
            return None, "no depth"
        depth = np.asarray(row.depth, dtype=np.float64)
        valid = valid_depth(depth, row.depth_valid)
        lo, hi = depth_range(depth, valid)
        return depth_to_rgb(depth, valid), f"depth {lo:.2f}-{hi:.2f}"
    if row.ccm is None:
        return None, "no CCM"
    base = row.image if row.ccm_base is None else row.ccm_base
    return ccm_overlay(base, row.ccm, row.ccm_valid), f"ccm: {len(row.ccm)}"


def _paste_fit(sheet: Image.Image, rgb: np.ndarray, x: int, y: int, tile: int, smooth: bool):
    """Scale ``rgb`` to fit a ``tile x tile`` cell (aspect kept) and paste it centred."""
    img = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8))
    scale = tile / max(img.size)
    size = (max(1, round(img.width * scale)), max(1, round(img.height * scale)))
    img = img.resize(size, Image.Resampling.BILINEAR if smooth else Image.Resampling.NEAREST)
    sheet.paste(img, (x + (tile - size[0]) // 2, y + (tile - size[1]) // 2))


def _fit_text(draw: ImageDraw.ImageDraw, font, text: str, width: int) -> str:
    while text and draw.textlength(text, font=font) > width - 2:
        text = text[:-1]
    return text
