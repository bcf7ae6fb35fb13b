"""Square object crops around a mask and their exact paste-back (stages ``crop`` and ``paste``).

Coordinates are continuous image coordinates with pixel edges at integers: pixel ``(i, j)``
(row, column) covers ``[j, j+1] x [i, i+1]`` and its value sits at its centre
``(x, y) = (j + 0.5, i + 0.5)``. A :class:`~mirascene.geometry.types.CropBox` is the square window
``[x0, x0 + size] x [y0, y0 + size]`` resampled to ``R x R``; crop pixel ``(a, b)`` has its
centre at image point ``(x0 + (b + 0.5) s, y0 + (a + 0.5) s)`` with ``s = size / R``.

Forward (:func:`crop_image`) samples the image at crop pixel centres; backward
(:func:`paste_crop`) samples the crop at full-image pixel centres, nearest neighbour, so that
each full pixel receives exactly one crop pixel. The window may extend past the image: what lies
outside is zero padding.

Reference: paper, Sec. "Scene assembly" and Appendix "Robust Geometric Alignment", paragraph
"Valid correspondence extraction" (square crop around the mask bounding box, box factor 1.2,
paste back by the inverse crop transform); docs/conventions.md, table "Paper hyperparameters".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from mirascene.geometry.types import CropBox, ObjectCrop

__all__ = [
    "BBox",
    "Pasted",
    "crop_box_from_mask",
    "crop_image",
    "crop_object",
    "mask_bbox",
    "paste_crop",
]

Interpolation = Literal["bilinear", "nearest"]


@dataclass(frozen=True)
class BBox:
    """Axis-aligned box ``[x0, x1] x [y0, y1]`` in continuous pixel-edge coordinates.

    For a mask, ``x0`` is the smallest column holding a True pixel and ``x1`` the largest plus
    one, so the box covers every mask pixel entirely (same for rows with ``y``).
    """

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    @property
    def center(self) -> tuple[float, float]:
        """``(x, y)`` centre of the box."""
        return (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))


@dataclass(frozen=True)
class Pasted:
    """Result of :func:`paste_crop`: a crop-space map resampled into the full image."""

    values: np.ndarray
    """``(H, W, C)`` or ``(H, W)``, the crop map's dtype; zero where not ``valid``."""
    valid: np.ndarray
    """``(H, W)`` bool: inside the crop window, crop-valid there and inside the mask."""


def mask_bbox(mask: np.ndarray) -> BBox:
    """Tight bounding box of a binary mask.

    ``x0 = min{j : any(mask[:, j])}``, ``x1 = max{j : ...} + 1`` (rows likewise for ``y``).

    Args:
        mask: ``(H, W)`` bool (anything with a truth value per pixel).

    Raises:
        ValueError: if the mask is not 2-D or holds no True pixel.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask must be (H, W), got shape {mask.shape}")
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        raise ValueError(f"mask of shape {mask.shape} is empty: no bounding box (no True pixel)")
    cols = np.flatnonzero(mask.any(axis=0))
    return BBox(x0=int(cols[0]), y0=int(rows[0]), x1=int(cols[-1]) + 1, y1=int(rows[-1]) + 1)


def crop_box_from_mask(mask: np.ndarray, resolution: int, box_factor: float = 1.2) -> CropBox:
    """Square crop window around a mask.

    With the mask bounding box ``B`` (:func:`mask_bbox`): ``size = box_factor * max(w_B, h_B)``
    and the window ``[cx - size/2, cx + size/2] x [cy - size/2, cy + size/2]`` is centred on
    ``B``'s centre ``(cx, cy)``. It may extend past the image (zero padding).

    Args:
        mask: ``(H, W)`` bool object mask.
        resolution: crop side ``R`` in pixels.
        box_factor: window side over the longer bbox side (paper: 1.2).
    """
    if int(resolution) != resolution or resolution < 1:
        raise ValueError(f"resolution must be a positive integer, got {resolution!r}")
    if not np.isfinite(box_factor) or box_factor <= 0:
        raise ValueError(f"box_factor must be positive, got {box_factor!r}")
    bb = mask_bbox(mask)
    size = float(box_factor) * max(bb.width, bb.height)
    cx, cy = bb.center
    h, w = np.shape(mask)
    return CropBox(
        x0=cx - size / 2.0,
        y0=cy - size / 2.0,
        size=size,
        resolution=int(resolution),
        image_height=int(h),
        image_width=int(w),
    )


def crop_image(
    image: np.ndarray, box: CropBox, interpolation: Interpolation = "bilinear"
) -> np.ndarray:
    """Resample an image into a crop window.

    Crop pixel ``(a, b)`` takes the image value at ``(x, y) = (x0 + (b+0.5) s, y0 + (a+0.5) s)``:

    * ``bilinear``: image pixel ``(i, j)`` holds its value at ``(j + 0.5, i + 0.5)``;
      ``I(x, y) = sum_{i,j} I_ij max(0, 1-|x-0.5-j|) max(0, 1-|y-0.5-i|)``, with the border
      pixels' values extended up to the image edge (the half pixel outside the outermost centres);
    * ``nearest``: the pixel containing the point, ``I[floor(y), floor(x)]``.

    Points outside the image ``[0, W) x [0, H)`` get 0 (zero padding) in both modes. The mapping
    is axis-aligned, so both modes are evaluated separably (rows, then columns).

    Args:
        image: ``(H, W, C)`` or ``(H, W)``; must match ``box.image_height/width``.
        box: the crop window.
        interpolation: ``"bilinear"`` or ``"nearest"``.

    Returns:
        ``(R, R, C)`` or ``(R, R)``. Nearest keeps the image dtype; bilinear keeps a floating
        dtype and gives float64 otherwise.
    """
    image = np.asarray(image)
    _check_image(image, box, "image")
    squeeze = image.ndim == 2
    img = image[..., None] if squeeze else image
    h, w = img.shape[:2]
    centres = np.arange(box.resolution, dtype=np.float64) + 0.5
    xs = box.x0 + centres * box.scale
    ys = box.y0 + centres * box.scale
    in_x = (xs >= 0) & (xs < w)
    in_y = (ys >= 0) & (ys < h)
    if interpolation == "nearest":
        cols = np.clip(np.floor(xs), 0, w - 1).astype(np.intp)
        rows = np.clip(np.floor(ys), 0, h - 1).astype(np.intp)
        out = img[rows][:, cols]
    elif interpolation == "bilinear":
        c0, c1, wc = _linear_taps(xs, w)
        r0, r1, wr = _linear_taps(ys, h)
        lo, hi = int(c0.min()), int(c1.max()) + 1  # only the columns the crop reads
        sub = img[:, lo:hi].astype(np.float64, copy=False)
        c0, c1 = c0 - lo, c1 - lo
        wr = wr[:, None, None]
        rows_i = sub[r0] * (1.0 - wr) + sub[r1] * wr  # (R, hi-lo, C)
        wc = wc[None, :, None]
        out = rows_i[:, c0] * (1.0 - wc) + rows_i[:, c1] * wc
        dtype = image.dtype if np.issubdtype(image.dtype, np.floating) else np.float64
        out = out.astype(dtype, copy=False)
    else:
        raise ValueError(f"interpolation must be 'bilinear' or 'nearest', got {interpolation!r}")
    out[~in_y] = 0
    out[:, ~in_x] = 0
    return out[..., 0] if squeeze else out


def crop_object(
    image: np.ndarray, mask: np.ndarray, resolution: int, box_factor: float = 1.2
) -> ObjectCrop:
    """One object's model input: the square crop around its mask (stage ``crop``).

    The window is :func:`crop_box_from_mask`; the RGB image is resampled bilinearly (uint8 is
    first divided by 255), the mask by nearest neighbour; both are zero padded.

    Args:
        image: ``(H, W, 3)`` RGB, float in ``[0, 1]`` or uint8.
        mask: ``(H, W)`` bool object mask.
        resolution: crop side ``R``.
        box_factor: window side over the longer bbox side.

    Returns:
        :class:`~mirascene.geometry.types.ObjectCrop` with ``image (R, R, 3)`` float32 and
        ``mask (R, R)`` bool.
    """
    image = np.asarray(image)
    mask = np.asarray(mask)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3) RGB, got shape {image.shape}")
    if mask.shape != image.shape[:2]:
        raise ValueError(f"mask shape {mask.shape} does not match image shape {image.shape}")
    if image.dtype == np.uint8:
        rgb = image.astype(np.float32) / np.float32(255.0)
    elif np.issubdtype(image.dtype, np.floating):
        rgb = image.astype(np.float32, copy=False)
    else:
        raise TypeError(f"image must be uint8 or float, got dtype {image.dtype}")
    box = crop_box_from_mask(mask, resolution, box_factor)
    return ObjectCrop(
        image=crop_image(rgb, box, "bilinear"),
        mask=crop_image(mask.astype(bool, copy=False), box, "nearest"),
        box=box,
    )


def paste_crop(
    crop_map: np.ndarray,
    box: CropBox,
    mask: np.ndarray | None = None,
    valid: np.ndarray | None = None,
) -> Pasted:
    """Paste a crop-space map back into the full image (the inverse crop transform).

    Nearest neighbour: full pixel ``(i, j)`` with centre ``(x, y) = (j + 0.5, i + 0.5)`` reads
    crop pixel ``(a, b) = (floor((y - y0) / s), floor((x - x0) / s))``. It is valid iff
    ``0 <= a, b < R``, ``valid[a, b]`` and ``mask[i, j]``.

    Args:
        crop_map: ``(R, R, C)`` or ``(R, R)`` map in crop space (e.g. a predicted CCM).
        box: the crop window it was predicted in.
        mask: optional ``(H, W)`` bool full-image mask (e.g. the object mask).
        valid: optional ``(R, R)`` bool crop-space validity (e.g. the predicted CCM validity).

    Returns:
        :class:`Pasted` with ``values`` ``(H, W, C)`` or ``(H, W)`` (zero where invalid) and
        ``valid`` ``(H, W)`` bool.
    """
    crop_map = np.asarray(crop_map)
    r = box.resolution
    if crop_map.ndim not in (2, 3) or crop_map.shape[:2] != (r, r):
        raise ValueError(
            f"crop_map must be ({r}, {r}) or ({r}, {r}, C) for this box, got {crop_map.shape}"
        )
    h, w = box.image_height, box.image_width
    a = np.floor((np.arange(h) + 0.5 - box.y0) / box.scale)
    b = np.floor((np.arange(w) + 0.5 - box.x0) / box.scale)
    ok_a = (a >= 0) & (a < r)
    ok_b = (b >= 0) & (b < r)
    a = np.clip(a, 0, r - 1).astype(np.intp)
    b = np.clip(b, 0, r - 1).astype(np.intp)
    ok = ok_a[:, None] & ok_b[None, :]
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != (r, r):
            raise ValueError(f"valid must be ({r}, {r}), got shape {valid.shape}")
        ok &= valid[a][:, b]
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (h, w):
            raise ValueError(f"mask must be the image shape ({h}, {w}), got {mask.shape}")
        ok &= mask
    values = crop_map[a][:, b]
    values[~ok] = 0
    return Pasted(values=values, valid=ok)


def _linear_taps(coords: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bilinear taps along one axis of length ``n``, values at ``k + 0.5``, edges extended.

    Returns the lower and upper indices (clipped into ``[0, n-1]``) and the upper weight.
    """
    t = coords - 0.5
    i0 = np.floor(t)
    frac = t - i0
    lo = np.clip(i0, 0, n - 1).astype(np.intp)
    hi = np.clip(i0 + 1, 0, n - 1).astype(np.intp)
    return lo, hi, frac


def _check_image(image: np.ndarray, box: CropBox, name: str) -> None:
    if image.ndim not in (2, 3):
        raise ValueError(f"{name} must be (H, W) or (H, W, C), got shape {image.shape}")
    if image.shape[:2] != (box.image_height, box.image_width):
        raise ValueError(
            f"{name} shape {image.shape} does not match the box's image size "
            f"({box.image_height}, {box.image_width})"
        )
