"""Depth sanity on reading: far outliers, NaN / inf marked valid, the depth scale of every
format, and decoding errors that name the file."""

import argparse
import zipfile

import numpy as np
import pytest
from PIL import Image

from mirascene.cli.app import build_parser
from mirascene.cli.reconstruct import read_inputs
from mirascene.depth import load_depth, load_pcm, make_camera
from mirascene.depth.files import FAR_DEPTH_FACTOR, FAR_DEPTH_PERCENTILE, sanitize_depth
from mirascene.geometry.camera import unproject_depth

H, W = 48, 64


def _room_mm(seed=0) -> np.ndarray:
    """A room 2 to 5 m deep, in millimetres."""
    rng = np.random.default_rng(seed)
    return rng.integers(2000, 5000, (H, W)).astype(np.uint16)


def test_sentinel_pixels_are_flagged_and_counted(tmp_path):
    mm = _room_mm()
    mm[10, 10] = mm[10, 11] = mm[11, 10] = 65535  # the 16-bit sentinel, inside one object
    mm[0, 0] = 0
    Image.fromarray(mm).save(tmp_path / "d.png")
    dm = load_depth(tmp_path / "d.png", fov_deg=60)
    # the limit by hand: k times the 99th percentile of the valid depths, in metres
    metres = mm[mm > 0] / 1000.0
    limit = FAR_DEPTH_FACTOR * np.percentile(metres, FAR_DEPTH_PERCENTILE)
    assert 5.0 < limit < 65.535
    assert dm.far_pixels == 3
    assert not dm.valid[10, 10] and not dm.valid[10, 11] and not dm.valid[11, 10]
    assert dm.valid.sum() == H * W - 4 and (dm.depth[~dm.valid] == 0).all()
    assert dm.depth.max() <= 5.0


def test_a_real_far_background_is_kept(tmp_path):
    d = _room_mm().astype(np.float32) / 1000.0
    d[:, : W // 10] = 30.0  # a window 10% of the image wide onto a street 30 m away
    np.save(tmp_path / "d.npy", d)
    dm = load_depth(tmp_path / "d.npy", fov_deg=60)
    assert dm.far_pixels == 0 and dm.valid.all()


def test_nan_and_inf_marked_valid_become_invalid():
    d = np.full((4, 5), 2.0, np.float32)
    d[0, 0], d[1, 1], d[2, 2] = np.nan, np.inf, -1.0
    depth, valid, far = sanitize_depth(d, np.ones((4, 5), bool), "x.npy")
    assert valid.sum() == 17 and not valid[0, 0] and not valid[1, 1] and not valid[2, 2]
    assert np.isfinite(depth).all() and far == 0
    with pytest.raises(ValueError, match=r"x\.npy: no valid depth .*marked valid"):
        sanitize_depth(np.full((4, 5), np.nan), np.ones((4, 5), bool), "x.npy")
    with pytest.raises(ValueError, match=r"x\.npy: no valid depth"):
        sanitize_depth(d, np.zeros((4, 5), bool), "x.npy")


def test_pcm_far_points_are_flagged(tmp_path):
    k = np.array([[50.0, 0, 32.0], [0, 50.0, 24.0], [0, 0, 1]])
    d = _room_mm().astype(np.float64) / 1000.0
    d[5, 5] = 1e19
    np.save(tmp_path / "pcm.npy", unproject_depth(d, k))
    dm = load_pcm(tmp_path / "pcm.npy")
    assert dm.far_pixels == 1 and not dm.valid[5, 5]
    np.testing.assert_allclose(dm.camera.intrinsics, k, atol=1e-6)


def test_depth_scale_applies_to_every_format(tmp_path):
    mm = _room_mm()
    Image.fromarray(mm).save(tmp_path / "d.png")
    np.save(tmp_path / "mm.npy", mm.astype(np.float32))  # a .npy in millimetres
    np.save(tmp_path / "m.npy", mm.astype(np.float32) / 1000)  # the default: metres
    ref = mm / 1000.0
    for name, scale in [("d.png", None), ("mm.npy", 1e-3), ("m.npy", None)]:
        dm = load_depth(tmp_path / name, fov_deg=60, scale=scale)
        np.testing.assert_allclose(dm.depth, ref, rtol=1e-6, err_msg=name)
    dm = load_depth(tmp_path / "d.png", fov_deg=60, scale=1e-4)  # tenths of millimetres
    np.testing.assert_allclose(dm.depth, ref / 10, rtol=1e-6)
    dm = load_depth(tmp_path / "m.npy", fov_deg=60, scale=2.0)
    np.testing.assert_allclose(dm.depth, ref * 2, rtol=1e-6)
    for bad in (0.0, -1.0, float("nan"), "x"):
        with pytest.raises(ValueError, match=r"m\.npy: depth scale must be a positive number"):
            load_depth(tmp_path / "m.npy", fov_deg=60, scale=bad)


def test_cli_depth_scale_reaches_npy_depth(tmp_path):
    mm = _room_mm()
    np.save(tmp_path / "mm.npy", mm.astype(np.float32))
    Image.fromarray(np.zeros((H, W, 3), np.uint8)).save(tmp_path / "img.png")
    mask = np.zeros((H, W), np.uint8)
    mask[10:20, 10:20] = 255
    Image.fromarray(mask).save(tmp_path / "m0.png")
    common = ["reconstruct", "--image", str(tmp_path / "img.png"), "--out", str(tmp_path / "o")]
    common += ["--masks", str(tmp_path / "m0.png"), "--depth", str(tmp_path / "mm.npy")]
    common += ["--fov", "60"]
    args: argparse.Namespace = build_parser().parse_args([*common, "--depth-scale", "0.001"])
    np.testing.assert_allclose(read_inputs(args).depth.depth, mm / 1000.0, rtol=1e-6)
    args = build_parser().parse_args(common)  # no scale: a .npy holds metres
    np.testing.assert_allclose(read_inputs(args).depth.depth, mm.astype(np.float32), rtol=1e-6)


def test_zero_byte_and_wrong_npy_files_name_the_file(tmp_path):
    (tmp_path / "empty.npy").write_bytes(b"")
    for load in (
        lambda p: load_depth(p, fov_deg=60),
        lambda p: load_pcm(p),
        lambda p: make_camera(W, H, intrinsics=p),
    ):
        with pytest.raises(ValueError, match=r"empty\.npy: not a readable \.npy"):
            load(tmp_path / "empty.npy")
    np.savez(tmp_path / "arch.npz", a=np.ones((H, W)))
    (tmp_path / "arch.npz").rename(tmp_path / "arch.npy")
    assert zipfile.is_zipfile(tmp_path / "arch.npy")
    with pytest.raises(ValueError, match=r"arch\.npy: not a readable \.npy depth \(an \.npz"):
        load_depth(tmp_path / "arch.npy", fov_deg=60)
    np.save(tmp_path / "c.npy", np.ones((H, W), np.complex64))
    with pytest.raises(ValueError, match=r"c\.npy: depth must be numeric, got dtype complex64"):
        load_depth(tmp_path / "c.npy", fov_deg=60)
    (tmp_path / "k.txt").write_text("")
    with pytest.raises(ValueError, match=r"k\.txt: intrinsics must be a finite 3 x 3 matrix"):
        make_camera(W, H, intrinsics=tmp_path / "k.txt")
    with pytest.raises(ValueError, match=r"nope\.npy: no such intrinsics file"):
        make_camera(W, H, intrinsics=tmp_path / "nope.npy")
