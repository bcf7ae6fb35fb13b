"""``mira-scene evaluate`` trusts a reconstruction folder only as one run's set: a file of another
run, a changed, missing or extra file make that scene an error row (exit 1 when every scene is
one), and ``--shard`` / ``--collect`` never merge records of another ``--pred`` folder or of
an earlier run in the same folder."""

import argparse
import json
import shutil

import numpy as np
import pytest
from PIL import Image
from scipy.ndimage import binary_erosion

from mirascene.assets import AssetLibrary
from mirascene.cli import evaluate, main
from mirascene.data.config import data_preset
from mirascene.data.generate import generate
from mirascene.evaluate.protocol import EvaluationConfig, evaluate_case
from mirascene.formats.cases import find_cases
from mirascene.formats.manifest import check_folder, recorded_run_id

FAST = EvaluationConfig(samples=512, emd_samples=64, silhouettes=False)


def _reconstruct(cases, pred, *extra) -> None:
    args = ["reconstruct", str(cases), "--out", str(pred), "--oracle", "--ccm-resolution", "48"]
    assert main([*args, "--occupancy-resolution", "24", *extra]) == 0


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two generated cases, reconstructed (oracle) into ``pred``; ``other``: the same with one
    mask of case 0 eroded (another run of that case)."""
    root = tmp_path_factory.mktemp("run_id")
    library = AssetLibrary(sources=("procedural",))
    generate("scenes", root / "gen", 2, data_preset("tiny"), library, seed=5, progress=False)
    gt = root / "gen" / "cases"
    _reconstruct(gt, root / "pred")
    changed = root / "changed"
    shutil.copytree(gt, changed)
    path = find_cases(changed)[0] / "input" / "mask_000.png"
    mask = np.asarray(Image.open(path)) > 0
    Image.fromarray(binary_erosion(mask, iterations=2).astype(np.uint8) * 255).save(path)
    _reconstruct(changed, root / "other")
    return gt, root / "pred", root / "other"


@pytest.fixture
def pred(runs, tmp_path):
    """A copy of the ``pred`` folders to tamper with."""
    shutil.copytree(runs[1], tmp_path / "pred")
    return tmp_path / "pred"


def _evaluate(*argv) -> int:
    parser = argparse.ArgumentParser()
    evaluate.register(parser.add_subparsers())
    fast = ["--samples", "512", "--emd-samples", "64", "--no-silhouettes", "--quiet"]
    args = parser.parse_args(["evaluate", *argv, *fast])
    return args.run(args)


def _case(gt, k=0):
    return find_cases(gt)[k]


def test_an_untouched_folder_passes_and_its_run_id_is_its_content(runs):
    gt, pred, other = runs
    name = _case(gt).name
    rid = check_folder(pred / name)
    assert rid is not None and rid == recorded_run_id(pred / name / "poses.json")
    assert check_folder(other / name) not in (None, rid)  # other bytes, another id
    assert check_folder(other / _case(gt, 1).name) == check_folder(pred / _case(gt, 1).name)
    result = evaluate_case(_case(gt), pred / name / "scene.glb", config=FAST)
    assert result.error is None and result.placed == len(result.objects)


@pytest.mark.parametrize(
    "tamper, culprit",
    [
        ("scene.glb of another run", "scene.glb"),
        ("poses.json status edited", "poses.json"),
        ("ccm file removed", "ccm/000.npy"),
        ("stale extra object", "objects/099.glb"),
        ("report.json of another run", "report.json"),
    ],
)
def test_a_folder_whose_files_disagree_is_refused(runs, pred, tamper, culprit):
    gt, _, other = runs
    name = _case(gt).name
    folder = pred / name
    if tamper == "scene.glb of another run":
        shutil.copy(other / name / "scene.glb", folder / "scene.glb")
    elif tamper == "poses.json status edited":
        poses = json.loads((folder / "poses.json").read_text())
        poses["object_000"]["status"] = "degenerate"
        (folder / "poses.json").write_text(json.dumps(poses, indent=2))
    elif tamper == "ccm file removed":
        (folder / "ccm" / "000.npy").unlink()
    elif tamper == "stale extra object":
        shutil.copy(folder / "objects" / "000.glb", folder / "objects" / "099.glb")
    else:
        shutil.copy(other / name / "report.json", folder / "report.json")
    with pytest.raises(ValueError, match=culprit.replace(".", r"\.")) as err:
        check_folder(folder)
    assert "\n" not in str(err.value)
    result = evaluate_case(_case(gt), folder / "scene.glb", config=FAST)
    assert result.error == str(err.value) and result.objects == ()


def test_evaluate_exits_non_zero_when_every_scene_is_an_error(runs, pred, tmp_path, capsys):
    gt, _, other = runs
    for case in find_cases(gt):  # every scene.glb changed after its run
        target = pred / case.name / "scene.glb"
        target.write_bytes(target.read_bytes() + b"\0")
    assert _evaluate("--gt", str(gt), "--pred", str(pred), "--out", str(tmp_path / "e")) == 1
    assert "every scene is an error" in capsys.readouterr().err
    doc = json.loads((tmp_path / "e" / "metrics.json").read_text())
    assert doc["summary"]["errors"] == 2 and doc["summary"]["scenes"] == 0
    shutil.copytree(other / _case(gt, 1).name, pred / _case(gt, 1).name, dirs_exist_ok=True)
    assert _evaluate("--gt", str(gt), "--pred", str(pred), "--out", str(tmp_path / "f")) == 0


def test_shards_never_merge_records_of_another_pred_or_run(runs, pred, tmp_path):
    gt, first, _ = runs
    out = tmp_path / "eval"
    assert _evaluate("--gt", str(gt), "--pred", str(first), "--out", str(out)) == 0
    assert len(json.loads((out / "metrics.json").read_text())["scenes"]) == 2
    # shard 0 of another --pred: case 1's record is first's, so it is not merged
    assert _evaluate("--gt", str(gt), "--pred", str(pred), "--out", str(out), "--shard", "0/2") == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert [s["name"] for s in doc["scenes"]] == [_case(gt).name]
    assert _evaluate("--gt", str(gt), "--pred", str(pred), "--out", str(out), "--shard", "1/2") == 0
    assert len(json.loads((out / "metrics.json").read_text())["scenes"]) == 2
    # case 0 reconstructed again in the same folder, differently: its record is stale
    changed = tmp_path / "changed"
    shutil.copytree(_case(gt), changed / _case(gt).name)
    path = changed / _case(gt).name / "input" / "mask_001.png"
    mask = np.asarray(Image.open(path)) > 0
    Image.fromarray(binary_erosion(mask, iterations=2).astype(np.uint8) * 255).save(path)
    _reconstruct(changed / _case(gt).name, pred / _case(gt).name)
    assert _evaluate("--gt", str(gt), "--pred", str(pred), "--out", str(out), "--collect") == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert [s["name"] for s in doc["scenes"]] == [_case(gt, 1).name]
