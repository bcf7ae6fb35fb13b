"""A segmentation on disk: ``OUT/masks/`` of a reconstruction.

    OUT/masks/000.png ...     one 0/255 mask per object, best first (object k is mask k; the
                              names of the input masks that the output writer keeps there)
    OUT/masks/masks.json      {"method", "count", "scores": [...], "seconds", "cached"}

``mira-scene evaluate`` reads ``masks.json``'s method to know that the objects were segmented
(not the user's masks, one per ground-truth object) and must be matched by their masks.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
from PIL import Image

from mirascene.formats.atomic import write_bytes_atomic, write_text_atomic
from mirascene.formats.images import read_mask
from mirascene.segment.types import Segmentation

INDEX = "masks.json"


def mask_name(k: int) -> str:
    """The file name of mask ``k`` in ``OUT/masks/``."""
    return f"{k:03d}.png"


def write_segmentation(folder: str | os.PathLike, seg: Segmentation, **extra) -> None:
    """Write ``seg`` into ``folder`` (``NNN.png`` and ``masks.json`` with ``extra``)."""
    folder = Path(folder)
    for k, mask in enumerate(seg.masks):
        buf = io.BytesIO()
        Image.fromarray(mask.astype(np.uint8) * 255).save(buf, format="PNG")
        write_bytes_atomic(folder / mask_name(k), buf.getvalue())
    record = {"method": seg.method, "count": seg.count, "scores": seg.scores.tolist()} | extra
    write_text_atomic(folder / INDEX, json.dumps(record, indent=1))


def read_segmentation(folder: str | os.PathLike, size: tuple[int, int]) -> Segmentation:
    """The segmentation :func:`write_segmentation` wrote into ``folder``; ``size`` is the
    image's ``(H, W)``. Raises ValueError naming the file on anything malformed."""
    folder = Path(folder)
    path = folder / INDEX
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        method, count, scores = str(record["method"]), int(record["count"]), record["scores"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: unreadable ({err})") from err
    if len(scores) != count:
        raise ValueError(f"{path}: {len(scores)} scores for {count} masks")
    masks = [read_mask(folder / mask_name(k), size) for k in range(count)]
    stack = np.stack(masks) if masks else np.zeros((0, *size), bool)
    return Segmentation(stack, np.asarray(scores, np.float64), method)


__all__ = ["INDEX", "mask_name", "read_segmentation", "write_segmentation"]
