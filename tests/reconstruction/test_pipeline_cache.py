"""Stage results cached in OUT/stages: a rerun loads everything, a changed mask reruns only its
object, ``--force`` reruns a stage and what follows, a corrupt file or a changed setting
recomputes exactly what it affects; failures are cached too."""

import json
import shutil

import numpy as np
import pytest
from PIL import Image
from scipy.ndimage import binary_erosion

from mirascene.cli import main
from mirascene.formats.glb import read_scene_glb, write_scene_glb
from mirascene.reconstruction.stages import STAGES


@pytest.fixture(scope="module")
def source(generated_case):
    return generated_case


@pytest.fixture
def case(source, tmp_path):
    shutil.copytree(source, tmp_path / "case")
    return tmp_path / "case"


def _run(case, out, *extra) -> dict:
    args = ["reconstruct", str(case), "--out", str(out), "--oracle", "--ccm-resolution", "64"]
    assert main([*args, "--occupancy-resolution", "32", *extra]) == 0
    return json.loads((out / "report.json").read_text())


def _computed(report) -> dict:
    return {s: report["stages"][s]["computed"] for s in STAGES}


def _masks(case) -> int:
    return len(list((case / "input").glob("mask_*.png")))


def test_a_rerun_loads_every_stage_and_writes_the_same(case, tmp_path):
    out = tmp_path / "out"
    first = _run(case, out)
    n = _masks(case)
    assert n >= 2 and _computed(first) == {s: list(range(n)) for s in STAGES}
    poses, glb = (out / "poses.json").read_text(), (out / "scene.glb").read_bytes()
    assert (out / "stages" / "manifest.json").is_file()
    second = _run(case, out)
    assert _computed(second) == {s: [] for s in STAGES}
    assert all(second["stages"][s]["cached"] == list(range(n)) for s in STAGES)
    assert set(second["stages_s"]) == set(STAGES)
    assert (out / "poses.json").read_text() == poses
    assert (out / "scene.glb").read_bytes() == glb
    assert second["objects"] == first["objects"]


def test_a_changed_mask_reruns_only_its_object(case, tmp_path):
    out = tmp_path / "out"
    _run(case, out)
    before = json.loads((out / "poses.json").read_text())
    path = case / "input" / "mask_001.png"
    mask = np.asarray(Image.open(path)) > 0
    eroded = binary_erosion(mask)
    assert eroded.sum() < mask.sum()
    Image.fromarray(eroded.astype(np.uint8) * 255).save(path)
    report = _run(case, out)
    every = list(range(_masks(case)))  # physics couples the objects (floor, contacts): all rerun
    assert _computed(report) == {s: every if s == "physics" else [1] for s in STAGES}
    after = json.loads((out / "poses.json").read_text())
    fit = lambda e: {k: v for k, v in e.items() if k not in ("run_id", "physics")}
    same = lambda k: fit(after[k]) == fit(before[k])  # a new run; the fits of the others stay
    assert all(same(k) for k in before if k != "object_001")
    assert after["object_001"]["inliers"] < before["object_001"]["inliers"]


def test_force_align_reruns_align_and_mesh(case, tmp_path):
    out = tmp_path / "out"
    _run(case, out)
    poses = (out / "poses.json").read_text()
    report = _run(case, out, "--force", "align")
    every = list(range(_masks(case)))
    rerun = ("align", "mesh", "physics")
    assert _computed(report) == {s: every if s in rerun else [] for s in STAGES}
    assert (out / "poses.json").read_text() == poses  # RANSAC is seeded


def test_a_corrupt_cache_file_is_recomputed(case, tmp_path):
    out = tmp_path / "out"
    _run(case, out)
    poses = (out / "poses.json").read_text()
    stored = out / "stages" / "object_000" / "predict.npz"
    stored.write_bytes(stored.read_bytes()[:100])  # truncated
    (out / "stages" / "object_001" / "align.npz").write_bytes(b"\x00garbage")
    report = _run(case, out)
    expected = {s: [] for s in STAGES} | {"predict": [0], "align": [1]}
    assert _computed(report) == expected
    assert (out / "poses.json").read_text() == poses


def test_changed_settings_rerun_the_stages_they_reach(case, tmp_path):
    out = tmp_path / "out"
    _run(case, out)
    every = list(range(_masks(case)))
    joint = _run(case, out, "--solver", "joint")
    rerun = ("align", "mesh", "physics")
    assert _computed(joint) == {s: every if s in rerun else [] for s in STAGES}
    oracle = _run(case, out, "--solver", "joint", "--oracle-mesh", "occupancy")  # predictor
    assert _computed(oracle) == {s: [] if s == "crop" else every for s in STAGES}
    args = ["reconstruct", str(case), "--out", str(out), "--oracle", "--ccm-resolution", "48"]
    assert main([*args, "--occupancy-resolution", "32", "--solver", "joint"]) == 0
    crop = json.loads((out / "report.json").read_text())
    assert _computed(crop) == {s: every for s in STAGES}


def test_failed_objects_are_cached_with_their_status(case, tmp_path):
    path = case / "input" / "mask_001.png"
    Image.fromarray(np.zeros_like(np.asarray(Image.open(path)))).save(path)
    out = tmp_path / "out"
    first = _run(case, out)
    assert first["objects"][1]["status"] == "failed" and "empty" in first["objects"][1]["message"]
    assert (out / "stages" / "object_001" / "crop.json").is_file()
    second = _run(case, out)
    assert _computed(second) == {s: [] for s in STAGES}
    assert second["objects"] == first["objects"]


def test_fewer_masks_drop_the_old_objects(case, tmp_path):
    out = tmp_path / "out"
    _run(case, out)
    n = _masks(case)
    last = f"{n - 1:03d}"
    (case / "input" / f"mask_{last}.png").unlink()
    glb = case / "gt" / "scene_camera.glb"  # the oracle's ground truth loses the object too
    gt = read_scene_glb(glb)[: n - 1]
    write_scene_glb(glb, [o.mesh for o in gt], [o.pose for o in gt])
    report = _run(case, out)
    assert len(report["objects"]) == n - 1
    assert not (out / "stages" / f"object_{last}").exists()
    manifest = json.loads((out / "stages" / "manifest.json").read_text())
    assert last not in manifest["objects"]
