"""The data engine end to end (tiny preset): exact CCM targets, amodal occupancy, case folders
that reload, reproducible and shardable generation, and the torch Dataset's targets."""

import filecmp
from pathlib import Path

import numpy as np
import pytest

from mirascene.assets import AssetLibrary
from mirascene.config import Shard
from mirascene.data.config import data_preset
from mirascene.data.dataset import SampleDataset, coord_cube_target, raw_pose_target
from mirascene.data.generate import generate, make_view
from mirascene.data.shards import read_index
from mirascene.data.views import object_samples
from mirascene.formats.cases import find_cases, read_case
from mirascene.geometry.transforms import quaternion_to_matrix
from mirascene.geometry.voxels import voxel_centers, voxelize

CFG = data_preset("tiny")
LIB = AssetLibrary(sources=("procedural",))


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("scenes")
    generate("scenes", out, 3, CFG, LIB, seed=5, progress=False)
    return out


def _occ(asset):
    return voxelize(asset.mesh, CFG.occupancy_resolution)


@pytest.mark.parametrize("kind", ["objects", "scenes"])
def test_crop_ccm_is_exact_and_canonical(kind):
    for j in range(3):
        view = make_view(kind, j, LIB, CFG, seed=1)
        samples = object_samples(view, CFG, _occ)
        assert samples, "every view holds at least one visible object"
        size = np.ptp(view.result.pcm[view.result.depth > 0], axis=0).max()
        for s in samples:
            v = s.crop_ccm_valid
            assert v.any()
            assert np.abs(s.crop_ccm[v]).max() <= 0.5 + 1e-6
            err = np.linalg.norm(s.pose.apply(s.crop_ccm[v]) - s.crop_pcm[v], axis=1)
            assert err.max() <= 1e-4 * size
            assert not s.crop_ccm[~v].any()
            assert (v <= s.crop_mask).all()  # the CCM lives inside the visible mask
            assert 0.0 <= s.occlusion <= 1.0
            assert s.occupancy.shape == (CFG.occupancy_resolution,) * 3


def test_scene_objects_are_amodal_and_occluded_sometimes():
    occl = []
    for j in range(4):
        view = make_view("scenes", j, LIB, CFG, seed=2)
        res = view.result
        assert 1 <= len(view.assets) <= CFG.scene_objects[1]
        for k in range(len(view.assets)):
            vis = res.instance == k
            assert vis.sum() >= CFG.min_visible_pixels
            assert (vis <= res.amodal[k]).all()
            occl.append(1 - vis.sum() / res.amodal[k].sum())
    assert max(occl) > 0.05  # the layouts do produce occlusion


def test_case_folders_reload_the_posed_ground_truth(scene_dir):
    cases = find_cases(scene_dir / "cases")
    assert len(cases) == 3
    entries = read_index(scene_dir)
    for case_dir in cases:
        case = read_case(case_dir)
        assert case.has_gt and case.masks.shape[0] == len(case.objects)
        for k, obj in enumerate(case.objects):
            m = case.masks[k]
            # ground-truth CCM = pose^-1 (PCM) on the mask lies in the canonical cube
            ccm = obj.pose.inverse().apply(case.pcm[m])
            assert np.abs(ccm).max() <= 0.5 + 1e-4
            assert any(e["view"] == case_dir.name and e["index"] == k for e in entries)


def test_same_seed_same_bytes_and_shards_add_up(tmp_path, scene_dir):
    again = tmp_path / "again"
    generate("scenes", again, 3, CFG, LIB, seed=5, progress=False)
    halves = tmp_path / "halves"
    for i in range(2):
        generate("scenes", halves, 3, CFG, LIB, seed=5, shard=Shard(i, 2), progress=False)
    files = sorted(p.relative_to(scene_dir) for p in scene_dir.rglob("*") if p.is_file())
    assert any(str(f).endswith(".npz") for f in files)
    for rel in files:
        if rel.parts[0] == "index":
            continue
        assert filecmp.cmp(scene_dir / rel, again / rel, shallow=False), rel
        assert filecmp.cmp(scene_dir / rel, halves / rel, shallow=False), rel
    assert read_index(halves) == read_index(scene_dir)


def test_dataset_targets(scene_dir):
    ds = SampleDataset(scene_dir, coord_cube_resolution=4)
    assert len(ds) == len(read_index(scene_dir))
    item = ds[0]
    r = CFG.ccm_resolution
    assert item["crop_image"].shape == (3, r, r) and item["ccm"].shape == (3, r, r)
    assert item["occupancy"].shape == (1,) + (CFG.occupancy_resolution,) * 3
    s = ds.sample(0)
    grid = voxel_centers(4).reshape(-1, 3)
    expect = np.array([s.pose.scale * s.pose.rotation @ x + s.pose.translation for x in grid])
    np.testing.assert_allclose(coord_cube_target(s, 4), expect, atol=1e-12)
    np.testing.assert_allclose(item["coord_cube"].numpy(), expect, atol=1e-5)
    raw = raw_pose_target(s)
    assert raw[0] == pytest.approx(s.pose.scale) and raw[1] >= 0
    np.testing.assert_allclose(quaternion_to_matrix(raw[1:5]), s.pose.rotation, atol=1e-10)
    fam = ds.entries[0]["family"]
    held = SampleDataset(scene_dir, exclude_families=[fam])
    assert all(e["family"] != fam for e in held.entries)
    only = SampleDataset(scene_dir, families=[fam])
    assert len(only) + len(held) == len(ds)


def test_preview_command_writes_a_sheet(scene_dir, tmp_path):
    from mirascene.cli import main

    out = tmp_path / "sheet.png"
    assert main(["data", "preview", str(scene_dir), "--out", str(out), "--count", "2"]) == 0
    assert out.stat().st_size > 1000
    assert Path(out).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_data_objects_command(tmp_path, capsys):
    from mirascene.cli import main

    out = tmp_path / "objects"
    args = ["data", "objects", "--out", str(out), "--count", "3", "--preset", "tiny"]
    assert main([*args, "--quiet", "--sources", "procedural", "--exclude-families", "mug"]) == 0
    assert "wrote 3 samples from 3 objects views" in capsys.readouterr().out
    entries = read_index(out)
    assert len(entries) == 3 and all(e["family"] != "mug" for e in entries)
    assert SampleDataset(out)[0]["crop_image"].shape == (3, CFG.ccm_resolution, CFG.ccm_resolution)
    for bad in (["--shard", "3/2"], ["--count", "0"]):
        with pytest.raises(SystemExit):
            main([*args, *bad])
    assert main([*args, "--image-size", "4"]) == 1  # DataConfig validation, reported by main
    assert "image_size must be >= 16" in capsys.readouterr().err


def test_data_family_weights(tmp_path):
    """``--family-weights box=0`` draws no box and is recorded in ``dataset.json``; a
    malformed weight is a usage error."""
    import json

    from mirascene.cli import main

    out = tmp_path / "objects"
    args = ["data", "objects", "--out", str(out), "--count", "4", "--preset", "tiny", "--quiet"]
    fams = ["--sources", "procedural", "--families", "box", "bowl"]
    assert main([*args, *fams, "--family-weights", "box=0"]) == 0
    assert {e["family"] for e in read_index(out)} == {"bowl"}
    assert json.loads((out / "dataset.json").read_text())["family_weights"] == {"box": 0.0}
    for bad in ("box", "box=-1", "box=x"):
        with pytest.raises(SystemExit):
            main([*args, "--out", str(tmp_path / "x"), *fams, "--family-weights", bad])


def test_reruns_refuse_other_datasets_and_shards_must_be_complete(tmp_path):
    out = tmp_path / "d"
    generate("objects", out, 2, CFG, LIB, seed=0, progress=False)
    with pytest.raises(ValueError, match="seed"):
        generate("objects", out, 2, CFG, LIB, seed=1, progress=False)
    generate("objects", out, 2, CFG, LIB, seed=0, progress=False)  # the same run again is fine
    half = tmp_path / "half"
    generate("objects", half, 4, CFG, LIB, seed=0, shard=Shard(1, 2), progress=False)
    with pytest.raises(ValueError, match=r"shards \[0\] of 2 are missing"):
        read_index(half)
    assert [e["view"] for e in read_index(half, partial=True)] == ["obj-0000001", "obj-0000003"]
    with pytest.raises(ValueError, match="no family"):
        SampleDataset(out, exclude_families=["no-such-family"])


def test_scene_with_every_object_dropped_is_consistent():
    import dataclasses

    cfg = dataclasses.replace(CFG, min_visible_pixels=10**6)
    view = make_view("scenes", 0, LIB, cfg, seed=0)
    assert view.assets == () and view.poses == ()
    assert (view.result.instance == -1).all()
