"""``mira-scene evaluate`` end to end on two generated tiny cases: CSV, JSON and the Markdown
table in the paper's column order; shards that add up to the whole run; error rows."""

import argparse
import csv
import json

import numpy as np
import pytest

from mirascene.assets import AssetLibrary
from mirascene.commands import evaluate
from mirascene.config import data_preset
from mirascene.data.cases import find_cases, read_case
from mirascene.data.generate import generate
from mirascene.export import write_scene_glb
from mirascene.types import Sim3

PAPER_ORDER = ["CD ↓", "FS@0.1 ↑", "EMD ↓", "3D-IoU ↑", "ICP-Rot ↓", "2D-IoU ↑", "ADD-S ↓"]
COLUMNS = ["cd", "fscore", "emd", "iou_3d", "icp_rot", "iou_2d", "add_s"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """GT cases and predictions: case 0 perturbed, case 1 identical to its ground truth."""
    root = tmp_path_factory.mktemp("evaluate_cmd")
    library = AssetLibrary(sources=("procedural",))
    generate("scenes", root / "gen", 2, data_preset("tiny"), library, progress=False)
    gt = root / "gen" / "cases"
    for j, case_dir in enumerate(find_cases(gt)):
        case = read_case(case_dir)
        poses = [o.pose for o in case.objects]
        if j == 0:
            poses = [Sim3(p.scale * 1.05, p.rotation, p.translation + 0.03) for p in poses]
        meshes = [o.mesh for o in case.objects]
        write_scene_glb(root / "pred" / case_dir.name / "scene.glb", meshes, poses)
    return gt, root / "pred", root


def _run(*argv) -> int:
    parser = argparse.ArgumentParser()
    evaluate.register(parser.add_subparsers())
    args = parser.parse_args(["evaluate", *argv, "--samples", "1024", "--emd-samples", "128"])
    return args.run(args)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_writes_csv_json_and_the_paper_table(data):
    gt, pred, root = data
    out = root / "out"
    assert _run("--gt", str(gt), "--pred", str(pred), "--out", str(out), "--quiet") == 0
    scenes = _rows(out / "scenes.csv")
    assert list(scenes[0])[:9] == ["scene", "objects", *COLUMNS]
    assert [r["scene"] for r in scenes] == [c.name for c in find_cases(gt)]
    same = scenes[1]  # the identical prediction
    assert float(same["cd"]) < 1e-20 and float(same["fscore"]) == 1.0
    assert float(same["iou_3d"]) == pytest.approx(1.0) and float(same["add_s"]) == 0.0
    assert float(same["iou_2d"]) == 1.0 and float(same["icp_rot"]) < 1e-6
    assert 0 < float(scenes[0]["add_s"]) and float(scenes[0]["iou_3d"]) < 0.99
    objects = _rows(out / "objects.csv")
    assert len(objects) == sum(int(r["objects"]) for r in scenes)
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["columns"] == COLUMNS and doc["summary"]["scenes"] == 2
    for m in COLUMNS:  # scenes weigh equally
        mean = np.mean([float(r[m]) for r in scenes])
        assert doc["summary"]["means"][m] == pytest.approx(mean)
    table = (out / "metrics.md").read_text().splitlines()
    header = [c.strip() for c in table[0].strip("|").split("|")]
    assert header == ["Scene", "Objects", *PAPER_ORDER]
    assert table[-1].startswith("| **Mean (2 scenes)**")


def test_shards_add_up_to_the_whole_run(data):
    gt, pred, root = data
    whole = root / "whole"
    _run("--gt", str(gt), "--pred", str(pred), "--out", str(whole), "--quiet")
    parts = root / "parts"
    for i in range(2):
        _run("--gt", str(gt), "--pred", str(pred), "--out", str(parts), "--shard", f"{i}/2")
    _run("--gt", str(gt), "--pred", str(pred), "--out", str(parts), "--collect")
    strip = lambda d: [{**s, "seconds": 0} for s in d["scenes"]]
    a = json.loads((whole / "metrics.json").read_text())
    b = json.loads((parts / "metrics.json").read_text())
    assert strip(a) == strip(b) and a["summary"] == b["summary"]
    assert (whole / "metrics.md").read_text() == (parts / "metrics.md").read_text()


def test_a_broken_scene_is_an_error_row_and_the_others_go_on(data, tmp_path):
    gt, pred, _ = data
    names = [c.name for c in find_cases(gt)]
    broken = tmp_path / "pred"
    kept = read_case(gt / names[0]).objects[:-1]
    write_scene_glb(broken / names[0] / "scene.glb", [o.mesh for o in kept], [o.pose for o in kept])
    (broken / names[1]).mkdir(parents=True)
    (broken / names[1] / "scene.glb").write_bytes((pred / names[1] / "scene.glb").read_bytes())
    out = tmp_path / "out"
    assert _run("--gt", str(gt), "--pred", str(broken), "--out", str(out), "--quiet") == 0
    rows = {r["scene"]: r for r in _rows(out / "scenes.csv")}
    assert rows[names[0]]["error"].startswith("object count mismatch")
    assert rows[names[0]]["cd"] == "" and rows[names[1]]["error"] == ""
    assert float(rows[names[1]]["fscore"]) == 1.0
    table = (out / "metrics.md").read_text()
    assert "Mean (1 scenes)" in table and f"`{names[0]}`: object count mismatch" in table
    missing = tmp_path / "missing"
    _run("--gt", str(gt), "--pred", str(tmp_path / "nothing"), "--out", str(missing), "--quiet")
    assert all("missing prediction" in r["error"] for r in _rows(missing / "scenes.csv"))
