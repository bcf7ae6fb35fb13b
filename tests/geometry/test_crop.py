"""Square object crops and their paste-back."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mirascene.geometry.crop import (
    crop_box_from_mask,
    crop_image,
    crop_object,
    mask_bbox,
    paste_crop,
)
from mirascene.geometry.types import CropBox


def _near_integer(x: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    return np.abs(x - np.round(x)) < tol


@st.composite
def masked_images(draw):
    """A random (H, W) non-empty mask (a random blob inside a random rectangle)."""
    h = draw(st.integers(3, 40))
    w = draw(st.integers(3, 40))
    r0 = draw(st.integers(0, h - 1))
    r1 = draw(st.integers(r0 + 1, h))
    c0 = draw(st.integers(0, w - 1))
    c1 = draw(st.integers(c0 + 1, w))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    mask = np.zeros((h, w), bool)
    mask[r0:r1, c0:c1] = rng.random((r1 - r0, c1 - c0)) < 0.7
    mask[r0, c0] = True
    return mask, rng


def test_bbox_and_crop_box_by_hand():
    mask = np.zeros((10, 12), bool)
    mask[2, 3] = mask[5, 7] = mask[4, 5] = True
    bb = mask_bbox(mask)
    assert (bb.x0, bb.y0, bb.x1, bb.y1) == (3, 2, 8, 6)
    assert (bb.width, bb.height) == (5, 4)
    assert bb.center == (5.5, 4.0)
    box = crop_box_from_mask(mask, resolution=8, box_factor=1.2)
    # side = 1.2 * max(5, 4) = 6, centred on (5.5, 4.0)
    assert box.size == pytest.approx(6.0)
    assert box.x0 == pytest.approx(5.5 - 3.0)
    assert box.y0 == pytest.approx(4.0 - 3.0)
    assert (box.resolution, box.image_height, box.image_width) == (8, 10, 12)
    assert box.scale == pytest.approx(6.0 / 8)


def test_empty_mask_raises():
    with pytest.raises(ValueError, match="empty"):
        mask_bbox(np.zeros((4, 5), bool))
    with pytest.raises(ValueError, match="empty"):
        crop_box_from_mask(np.zeros((4, 5), bool), 16)


def test_nearest_crop_by_hand():
    image = np.arange(16).reshape(4, 4)
    box = CropBox(x0=0.0, y0=0.0, size=4.0, resolution=2, image_height=4, image_width=4)
    # crop centres at image points (1, 1), (3, 1), (1, 3), (3, 3) -> pixels (1,1), (1,3), ...
    np.testing.assert_array_equal(crop_image(image, box, "nearest"), [[5, 7], [13, 15]])


@settings(max_examples=80, deadline=None)
@given(data=masked_images(), factor=st.floats(1.0, 3.0), box_factor=st.floats(1.0, 2.0))
def test_crop_paste_crop_is_identity_when_downsampling(data, factor, box_factor):
    mask, rng = data
    h, w = mask.shape
    bb = mask_bbox(mask)
    side = box_factor * max(bb.width, bb.height)
    resolution = max(1, int(side / factor))
    box = crop_box_from_mask(mask, resolution, box_factor)
    assert box.scale >= 1.0
    crop_map = rng.normal(size=(resolution, resolution, 3))
    pasted = paste_crop(crop_map, box, mask=mask)
    back = crop_image(pasted.values, box, "nearest")
    back_valid = crop_image(pasted.valid, box, "nearest")
    # crop pixel centres in the image; the image pixel holding each
    centres = np.arange(resolution) + 0.5
    xs, ys = box.x0 + centres * box.scale, box.y0 + centres * box.scale
    inside = ((ys >= 0) & (ys < h))[:, None] & ((xs >= 0) & (xs < w))[None, :]
    rows = np.clip(np.floor(ys), 0, h - 1).astype(int)
    cols = np.clip(np.floor(xs), 0, w - 1).astype(int)
    expect = inside & mask[rows][:, cols]
    # a centre exactly on an image pixel edge (possible when scale == 1) is shared by two pixels
    expect &= ~_near_integer(ys)[:, None] & ~_near_integer(xs)[None, :]
    np.testing.assert_array_equal(back[expect], crop_map[expect])
    assert back_valid[expect].all()
    # and nothing outside the image or the mask came back
    assert not back_valid[~(inside & mask[rows][:, cols])].any()


@settings(max_examples=80, deadline=None)
@given(data=masked_images(), factor=st.floats(1.0, 3.0), box_factor=st.floats(1.0, 2.0))
def test_full_crop_paste_is_identity_on_mask_when_upsampling(data, factor, box_factor):
    mask, rng = data
    h, w = mask.shape
    bb = mask_bbox(mask)
    side = box_factor * max(bb.width, bb.height)
    resolution = math.ceil(side * factor)
    box = crop_box_from_mask(mask, resolution, box_factor)
    assert box.scale <= 1.0
    full = rng.normal(size=(h, w, 2))
    crop = crop_image(full, box, "nearest")
    pasted = paste_crop(crop, box, mask=mask)
    np.testing.assert_array_equal(pasted.valid, mask)  # the window holds the whole mask
    # crop coordinates of the full pixel centres; an exact crop pixel edge (scale == 1) is a tie
    a = (np.arange(h) + 0.5 - box.y0) / box.scale
    b = (np.arange(w) + 0.5 - box.x0) / box.scale
    check = mask & ~_near_integer(a)[:, None] & ~_near_integer(b)[None, :]
    np.testing.assert_array_equal(pasted.values[check], full[check])
    assert (pasted.values[~mask] == 0).all()


@pytest.mark.parametrize("interpolation", ["nearest", "bilinear"])
def test_zero_padding_outside_image(interpolation):
    h, w = 20, 30
    mask = np.zeros((h, w), bool)
    mask[0:6, 25:30] = True  # top-right corner: the 1.5x window sticks out of the image
    box = crop_box_from_mask(mask, resolution=17, box_factor=1.5)
    out = crop_image(np.ones((h, w, 3)), box, interpolation)
    centres = np.arange(17) + 0.5
    xs, ys = box.x0 + centres * box.scale, box.y0 + centres * box.scale
    inside = ((ys >= 0) & (ys < h))[:, None] & ((xs >= 0) & (xs < w))[None, :]
    assert (~inside).any() and inside.any()
    np.testing.assert_array_equal(out[inside], 1.0)
    np.testing.assert_array_equal(out[~inside], 0.0)


@settings(max_examples=80, deadline=None)
@given(
    h=st.integers(2, 30),
    w=st.integers(2, 30),
    x0=st.floats(-10, 30),
    y0=st.floats(-10, 30),
    size=st.floats(0.5, 40),
    resolution=st.integers(1, 40),
    coef=st.lists(st.floats(-5, 5), min_size=9, max_size=9),
)
def test_bilinear_crop_of_linear_ramp(h, w, x0, y0, size, resolution, coef):
    # pixel (i, j) holds f(j + 0.5, i + 0.5) with f(x, y) = a + b x + c y, per channel
    a, b, c = np.array(coef).reshape(3, 3)
    rows, cols = np.indices((h, w))
    image = a + b * (cols[..., None] + 0.5) + c * (rows[..., None] + 0.5)
    box = CropBox(x0, y0, size, resolution, h, w)
    out = crop_image(image, box, "bilinear")
    centres = np.arange(resolution) + 0.5
    xs, ys = x0 + centres * box.scale, y0 + centres * box.scale
    inside = ((ys >= 0) & (ys < h))[:, None] & ((xs >= 0) & (xs < w))[None, :]
    # bilinear interpolation reproduces a linear function exactly between the outermost pixel
    # centres; in the half pixel beyond them the border value is extended (clamped coordinate)
    xc, yc = np.clip(xs, 0.5, w - 0.5), np.clip(ys, 0.5, h - 0.5)
    expected = a + b * xc[None, :, None] + c * yc[:, None, None]
    np.testing.assert_allclose(
        out[inside], np.broadcast_to(expected, out.shape)[inside], atol=1e-9, rtol=1e-9
    )
    assert (out[~inside] == 0).all()


def test_crop_box_json_round_trip():
    mask = np.zeros((50, 70), bool)
    mask[10:23, 31:60] = True
    box = crop_box_from_mask(mask, 296)
    loaded = CropBox.from_dict(json.loads(json.dumps(box.to_dict())))
    assert loaded == box


def test_crop_object_uint8_and_mask():
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    mask = np.zeros((40, 50), bool)
    mask[5:30, 12:20] = True
    obj = crop_object(image, mask, resolution=32)
    assert obj.image.shape == (32, 32, 3) and obj.image.dtype == np.float32
    assert obj.mask.shape == (32, 32) and obj.mask.dtype == bool
    assert obj.box == crop_box_from_mask(mask, 32)
    ref = crop_image(image.astype(np.float64) / 255.0, obj.box, "bilinear")
    np.testing.assert_allclose(obj.image, ref, atol=1e-6)
    assert 0.0 <= obj.image.min() and obj.image.max() <= 1.0
    # the mask crop marks exactly the crop pixels whose centre falls in the mask rectangle
    centres = np.arange(32) + 0.5
    xs, ys = obj.box.x0 + centres * obj.box.scale, obj.box.y0 + centres * obj.box.scale
    expect = ((ys >= 5) & (ys < 30))[:, None] & ((xs >= 12) & (xs < 20))[None, :]
    np.testing.assert_array_equal(obj.mask, expect)


def test_paste_respects_crop_valid():
    mask = np.ones((16, 16), bool)
    box = CropBox(x0=4.0, y0=4.0, size=8.0, resolution=4, image_height=16, image_width=16)
    crop_map = np.arange(16.0).reshape(4, 4)
    crop_valid = np.ones((4, 4), bool)
    crop_valid[0, 0] = False
    pasted = paste_crop(crop_map, box, mask=mask, valid=crop_valid)
    # each crop pixel covers a 2 x 2 block of full pixels starting at (4, 4)
    expected_valid = np.zeros((16, 16), bool)
    expected_valid[4:12, 4:12] = True
    expected_valid[4:6, 4:6] = False
    np.testing.assert_array_equal(pasted.valid, expected_valid)
    expected_values = np.kron(crop_map, np.ones((2, 2)))
    expected_values[0:2, 0:2] = 0.0
    np.testing.assert_array_equal(pasted.values[4:12, 4:12], expected_values)
    assert (pasted.values[~expected_valid] == 0).all()


def test_shape_errors():
    box = CropBox(0.0, 0.0, 4.0, 4, 8, 8)
    with pytest.raises(ValueError, match="does not match"):
        crop_image(np.zeros((7, 8)), box)
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        paste_crop(np.zeros((5, 5)), box)
    with pytest.raises(ValueError, match="interpolation"):
        crop_image(np.zeros((8, 8)), box, "cubic")
