"""The image format policy: the RGB image may be PNG or JPEG, masks and depth images must be
PNG; BMP, TIFF, GIF, WebP (and a JPEG mask) are one-line errors naming the file and the rule,
whatever the file is called; through ``mira-scene reconstruct`` nothing is written."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from mirascene.cli import main
from mirascene.depth import load_depth
from mirascene.formats.images import read_image, read_mask

H, W = 24, 32
OTHERS = ["BMP", "TIFF", "GIF", "WEBP"]


def _rgb() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)


def _mask() -> np.ndarray:
    m = np.zeros((H, W), np.uint8)
    m[5:15, 8:20] = 255
    return m


def _save(path, array, fmt):
    Image.fromarray(array).save(path, format=fmt)
    return path


@pytest.mark.parametrize("fmt", ["PNG", "JPEG"])
def test_the_image_may_be_png_or_jpeg(tmp_path, fmt):
    path = _save(tmp_path / "img.any", _rgb(), fmt)  # the content decides, not the name
    reference = np.asarray(Image.open(path).convert("RGB"))
    np.testing.assert_array_equal(read_image(path), reference)


@pytest.mark.parametrize("fmt", OTHERS)
def test_other_image_formats_are_refused(tmp_path, fmt):
    path = _save(tmp_path / "img.png", _rgb(), fmt)  # named .png, but it is not one
    with pytest.raises(
        ValueError, match=rf"img\.png: a {fmt} file; the input image must be PNG or"
    ):
        read_image(path)


@pytest.mark.parametrize("fmt", ["JPEG", *OTHERS])
def test_masks_must_be_png(tmp_path, fmt):
    path = _save(tmp_path / "mask.png", _mask(), fmt)
    with pytest.raises(ValueError, match=rf"mask\.png: a {fmt} file; masks and depth .* PNG") as e:
        read_mask(path)
    assert "\n" not in str(e.value)
    png = _save(tmp_path / "ok.png", _mask(), "PNG")
    np.testing.assert_array_equal(read_mask(png), _mask() > 0)


def test_a_16_bit_depth_tiff_is_refused(tmp_path):
    mm = np.full((H, W), 2500, np.uint16)
    buf = io.BytesIO()
    Image.fromarray(mm).save(buf, format="TIFF")
    (tmp_path / "depth.png").write_bytes(buf.getvalue())
    with pytest.raises(ValueError, match=r"depth\.png: a TIFF file; masks and depth images"):
        load_depth(tmp_path / "depth.png", fov_deg=60)


def test_reconstruct_refuses_a_bmp_mask_and_writes_nothing(tmp_path, capsys):
    _save(tmp_path / "scene.jpg", _rgb(), "JPEG")
    _save(tmp_path / "m0.png", _mask(), "PNG")
    _save(tmp_path / "m1.bmp", _mask(), "BMP")
    np.save(tmp_path / "depth.npy", np.full((H, W), 2.0, np.float32))
    out = tmp_path / "out"
    args = ["reconstruct", "--image", str(tmp_path / "scene.jpg"), "--oracle"]
    args += ["--masks", str(tmp_path / "m0.png"), str(tmp_path / "m1.bmp")]
    assert main([*args, "--depth", str(tmp_path / "depth.npy"), "--fov", "60", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert "m1.bmp: a BMP file; masks and depth images must be PNG" in err and "\n" not in err
    assert not out.exists()
