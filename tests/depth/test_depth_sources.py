"""Depth sources against the camera model they must reproduce, and their error messages."""

import numpy as np
import pytest
from PIL import Image

from mirascene.depth import (
    fit_scale_shift,
    load_case_depth,
    load_depth,
    load_pcm,
    load_rgbd,
    make_camera,
)
from mirascene.geometry.camera import intrinsics_from_fov, unproject_depth


def _depth(h=24, w=32, seed=0):
    rng = np.random.default_rng(seed)
    return (2.0 + rng.random((h, w))).astype(np.float32)


def test_npy_depth_and_its_point_map(tmp_path):
    d = _depth()
    d[0, 0] = np.nan
    d[1, 1] = -1.0
    np.save(tmp_path / "d.npy", d)
    dm = load_depth(tmp_path / "d.npy", fov_deg=60)
    assert not dm.valid[0, 0] and not dm.valid[1, 1] and dm.valid.sum() == d.size - 2
    k = intrinsics_from_fov(np.deg2rad(60), 32, 24)
    np.testing.assert_allclose(dm.camera.intrinsics, k)
    ref = unproject_depth(np.where(dm.valid, d, np.nan), k)
    np.testing.assert_allclose(dm.pcm[dm.valid], ref[dm.valid], rtol=1e-6)
    assert (dm.pcm[~dm.valid] == 0).all()


def test_png16_with_scale_and_rgbd(tmp_path):
    mm = (np.arange(24 * 32).reshape(24, 32) % 5000 + 500).astype(np.uint16)
    mm[3, 4] = 0  # invalid
    Image.fromarray(mm).save(tmp_path / "d.png")
    Image.fromarray(np.zeros((24, 32, 3), np.uint8)).save(tmp_path / "c.png")
    rgb, dm = load_rgbd(tmp_path / "c.png", tmp_path / "d.png", fov_deg=50)
    assert rgb.shape == (24, 32, 3)
    np.testing.assert_allclose(dm.depth[dm.valid], mm[dm.valid] / 1000.0, rtol=1e-6)
    assert not dm.valid[3, 4]
    Image.fromarray(np.zeros((20, 32, 3), np.uint8)).save(tmp_path / "small.png")
    with pytest.raises(ValueError, match=r"d\.png: depth is"):
        load_rgbd(tmp_path / "small.png", tmp_path / "d.png", fov_deg=50)


def test_point_map_recovers_the_intrinsics(tmp_path):
    k = np.array([[40.0, 0, 15.0], [0, 38.0, 13.0], [0, 0, 1]])
    pcm = unproject_depth(_depth(), k)
    np.save(tmp_path / "pcm.npy", pcm)
    dm = load_pcm(tmp_path / "pcm.npy")
    np.testing.assert_allclose(dm.camera.intrinsics, k, atol=1e-6)
    np.testing.assert_allclose(dm.pcm, pcm, atol=1e-5)


def test_case_folder_depth(tmp_path):
    from mirascene.assets import AssetLibrary
    from mirascene.data.config import data_preset
    from mirascene.data.generate import generate
    from mirascene.formats.cases import find_cases, read_case

    generate(
        "scenes",
        tmp_path,
        1,
        data_preset("tiny"),
        AssetLibrary(sources=("procedural",)),
        progress=False,
    )
    case_dir = find_cases(tmp_path / "cases")[0]
    dm, case = load_case_depth(case_dir), read_case(case_dir)
    np.testing.assert_array_equal(dm.valid, case.valid)
    np.testing.assert_allclose(dm.pcm[dm.valid], case.pcm[case.valid], atol=1e-5)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (np.full((4, 4), np.nan, np.float32), "no valid depth"),
        (np.zeros((4, 4, 2), np.float32), r"\(H, W\) map"),
        (np.array(["a", "b"]), "numeric"),
    ],
)
def test_bad_depth_files_name_themselves(tmp_path, content, message):
    np.save(tmp_path / "bad.npy", content)
    with pytest.raises(ValueError, match=message):
        load_depth(tmp_path / "bad.npy", fov_deg=60)
    (tmp_path / "x.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match=r"x\.png"):
        load_depth(tmp_path / "x.png", fov_deg=60)
    with pytest.raises(ValueError, match="exactly one"):
        make_camera(4, 4)
    with pytest.raises(ValueError, match="no such"):
        load_depth(tmp_path / "missing.npy", fov_deg=60)


def test_scale_shift_recovers_an_affine_map_and_ignores_trimmed_outliers():
    rng = np.random.default_rng(1)
    rel = rng.random((30, 30))
    metric = 3.5 * rel + 1.25
    fit = fit_scale_shift(rel, metric)
    assert fit.scale == pytest.approx(3.5) and fit.shift == pytest.approx(1.25)
    assert fit.rmse < 1e-12
    dirty = metric.copy()
    dirty.flat[:20] += 50.0
    robust = fit_scale_shift(rel, dirty, trim=0.05)
    assert robust.scale == pytest.approx(3.5, rel=1e-6)
    with pytest.raises(ValueError, match="distinct"):
        fit_scale_shift(np.ones(5), np.arange(5.0))
