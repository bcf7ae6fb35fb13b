"""Sample files and indexes: exact round trip, reproducible bytes, clear errors."""

import json

import numpy as np
import pytest

from mirascene.data.shards import (
    load_sample,
    npz_bytes,
    read_index,
    sample_arrays,
    write_index,
    write_manifest,
    write_sample,
)
from mirascene.data.types import ObjectSample
from mirascene.geometry.transforms import random_rotation
from mirascene.geometry.types import CropBox, PinholeCamera, Sim3


def make_sample(seed=0, h=24, r=8, n=8):
    rng = np.random.default_rng(seed)
    return ObjectSample(
        image=rng.integers(0, 256, (h, h, 3), dtype=np.uint8),
        mask=rng.random((h, h)) > 0.5,
        box=CropBox(2.5, 3.0, 12.0, r, h, h),
        crop_image=rng.integers(0, 256, (r, r, 3), dtype=np.uint8),
        crop_mask=rng.random((r, r)) > 0.5,
        crop_ccm=rng.uniform(-0.5, 0.5, (r, r, 3)).astype(np.float32),
        crop_ccm_valid=rng.random((r, r)) > 0.3,
        crop_pcm=rng.normal(size=(r, r, 3)).astype(np.float32),
        occupancy=rng.random((n, n, n)) > 0.7,
        pose=Sim3(1.7, random_rotation(rng), rng.normal(size=3)),
        camera=PinholeCamera.from_fov(0.9, h, h),
        asset="procedural/table/000001",
        family="table",
        occlusion=0.25,
        view="scn-0000001",
        index=2,
    )


def test_sample_round_trip(tmp_path):
    s = make_sample()
    entry = write_sample(tmp_path, "scn-0000001-02", s)
    back = load_sample(tmp_path, entry)
    for key, value in sample_arrays(s).items():
        if key != "meta":
            np.testing.assert_array_equal(sample_arrays(back)[key], value, err_msg=key)
    assert back.box == s.box and back.asset == s.asset and back.occlusion == s.occlusion
    np.testing.assert_array_equal(back.occupancy, s.occupancy)
    np.testing.assert_array_equal(back.pose.matrix, s.pose.matrix)
    assert entry["pixels"] == int(s.mask.sum()) and entry["family"] == "table"


def test_bytes_are_reproducible():
    a, b = npz_bytes(sample_arrays(make_sample(3))), npz_bytes(sample_arrays(make_sample(3)))
    assert a == b
    assert a != npz_bytes(sample_arrays(make_sample(4)))


def test_index_merges_shards_and_reports_corruption(tmp_path):
    write_manifest(tmp_path, {"kind": "objects"})
    with pytest.raises(ValueError, match="no index files"):
        read_index(tmp_path)
    entry = lambda i: {"id": i, "family": "x", "file": f"samples/{i}.npz"}
    write_index(tmp_path, [entry("b")], 1, 2)
    with pytest.raises(ValueError, match="missing"):
        read_index(tmp_path)
    write_index(tmp_path, [entry("a"), entry("c")], 0, 2)
    assert [e["id"] for e in read_index(tmp_path)] == ["a", "b", "c"]
    write_index(tmp_path, [entry("a")], 0, 1)  # a stale index of another shard count
    with pytest.raises(ValueError, match="different shard counts"):
        read_index(tmp_path)
    (tmp_path / "index" / "00000-of-00001.jsonl").unlink()
    (tmp_path / "index" / "00001-of-00002.jsonl").write_text("{broken\n")
    with pytest.raises(ValueError, match=r"00001-of-00002\.jsonl:1"):
        read_index(tmp_path)


def test_bad_files_name_themselves(tmp_path):
    with pytest.raises(ValueError, match=r"dataset\.json"):
        read_index(tmp_path)
    (tmp_path / "dataset.json").write_text(json.dumps({"format": "other/9"}))
    with pytest.raises(ValueError, match="unknown format"):
        read_index(tmp_path)
    (tmp_path / "samples").mkdir()
    (tmp_path / "samples" / "x.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match=r"x\.npz"):
        load_sample(tmp_path, {"file": "samples/x.npz"})
