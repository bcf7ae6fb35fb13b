"""The user's input files: an RGB image and one binary mask per object.

Bad input raises a ``ValueError`` naming the file: a missing file, a corrupted or unreadable
image, an image larger than :data:`MAX_IMAGE_SIDE` pixels on a side, a mask that is not binary
or whose size differs from the image's, a file of another format than PNG or JPEG for the
image (:data:`IMAGE_FORMATS`) or PNG for a mask or depth image (:data:`MASK_FORMATS`; BMP, TIFF,
GIF, WebP, ... are refused, whatever the file is named). Case folders
(:mod:`mirascene.formats.cases`) and depth PNGs (:mod:`mirascene.depth.files`) are read with the
same functions. An empty mask is no error here: that object fails in the pipeline and the rest
of the scene goes on.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

_GREY_MODES = ("1", "L", "I", "I;16", "I;16B", "I;16L")

IMAGE_FORMATS = ("PNG", "JPEG")
"""File formats accepted for the RGB input image (lossy JPEG is fine for colour)."""
MASK_FORMATS = ("PNG",)
"""File formats accepted for masks and depth images: lossless only (JPEG would blur a binary
mask's edge into grey values and change depth values); BMP, TIFF, GIF, WebP ... are refused."""

MAX_IMAGE_SIDE = 8192
"""Largest width or height accepted for an input image, mask or depth PNG, in pixels (an
8192 x 8192 RGB image decodes to 192 MiB); larger images are refused before they are decoded."""


def read_image(path: str | os.PathLike) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB; an alpha channel is dropped, grey and palette images expanded."""
    img = open_image(path, IMAGE_FORMATS)
    if img.mode not in ("1", "L", "LA", "P", "PA", "RGB", "RGBA"):
        raise ValueError(f"{path}: unsupported image mode {img.mode!r} (expected 8-bit RGB)")
    return np.asarray(img.convert("RGB"), dtype=np.uint8)


def read_mask(path: str | os.PathLike, size: tuple[int, int] | None = None) -> np.ndarray:
    """``(H, W)`` bool from a binary PNG: 0 and one other value (0/255, 0/1, ...), grey or with
    equal colour channels, opaque. ``size`` is the image's ``(H, W)``; a mismatch is an error."""
    img = open_image(path, MASK_FORMATS)
    if img.mode in _GREY_MODES:
        arr = np.asarray(img)
    else:
        rgba = np.asarray(img.convert("RGBA"))
        if (rgba[..., 3] != 255).any():
            raise ValueError(f"{path}: mask has transparent pixels; expected an opaque mask")
        if (rgba[..., :3] != rgba[..., :1]).any():
            raise ValueError(f"{path}: colour mask (channels differ); expected a binary mask")
        arr = rgba[..., 0]
    if size is not None and arr.shape != tuple(size):
        h, w = size
        raise ValueError(f"{path}: mask is {arr.shape[1]} x {arr.shape[0]}, image is {w} x {h}")
    values = np.unique(arr)
    if np.count_nonzero(values) > 1:
        others = values[values != 0]
        raise ValueError(
            f"{path}: mask is not binary ({len(others)} values besides 0, e.g. "
            f"{others[:4].tolist()}); expected 0 and one other value"
        )
    return arr != 0


def read_masks(paths: Sequence[str | os.PathLike], size: tuple[int, int]) -> np.ndarray:
    """``(K, H, W)`` bool, one :func:`read_mask` per path."""
    if not paths:
        raise ValueError("give at least one mask (--masks M0.png ...)")
    return np.stack([read_mask(p, size) for p in paths])


class ImageTooLarge(ValueError):
    """An image over :data:`MAX_IMAGE_SIDE` on a side (the message names the file)."""


class UnsupportedFormat(ValueError):
    """An image file of a format that its role does not accept (the message names the file)."""


def open_image(path: str | os.PathLike, formats: Sequence[str] = MASK_FORMATS) -> Image.Image:
    """The decoded image of ``path`` (a PIL image, loaded and closed on the file).

    ``formats`` are the accepted file formats (PIL's names, read from the file's content, not
    its name): :data:`IMAGE_FORMATS` for the RGB image, :data:`MASK_FORMATS` (the default) for
    masks and depth PNGs.

    Raises:
        ValueError: naming the file, when it is missing, not a decodable image, of a format not
            in ``formats``, or larger than :data:`MAX_IMAGE_SIDE` on a side (checked on the
            header, before decoding; PIL's own decompression-bomb limit, about 179 million
            pixels, is reported the same way).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: missing (no such file)")
    limit = f"images are limited to {MAX_IMAGE_SIDE} x {MAX_IMAGE_SIDE} pixels"
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            img = Image.open(path)
        kind = "JPEG" if img.format == "MPO" else img.format  # MPO: a camera's multi-picture JPEG
        if kind not in formats:
            img.close()
            rule = _ROLE.get(tuple(formats), f"expected {' or '.join(formats)}")
            raise UnsupportedFormat(f"{path}: a {kind or 'unknown'} file; {rule}")
        w, h = img.size
        if max(w, h) > MAX_IMAGE_SIDE:
            img.close()
            raise ImageTooLarge(f"{path}: image is {w} x {h}; {limit}")
        img.load()
    except Image.DecompressionBombError as err:
        raise ImageTooLarge(f"{path}: image too large ({err}); {limit}") from err
    except (OSError, SyntaxError, ValueError, EOFError, UnidentifiedImageError) as err:
        if isinstance(err, (ImageTooLarge, UnsupportedFormat)):
            raise
        raise ValueError(f"{path}: corrupted or unreadable image ({err})") from err
    return img


_ROLE = {
    IMAGE_FORMATS: "the input image must be PNG or JPEG",
    MASK_FORMATS: "masks and depth images must be PNG (lossless)",
}

__all__ = [
    "IMAGE_FORMATS",
    "MASK_FORMATS",
    "MAX_IMAGE_SIDE",
    "ImageTooLarge",
    "UnsupportedFormat",
    "open_image",
    "read_image",
    "read_mask",
    "read_masks",
]
