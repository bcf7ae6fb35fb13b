"""``mira-scene evaluate`` end to end on two generated tiny cases: CSV, JSON and the Markdown
table in the paper's column order with the placed column; shards that add up to the whole run;
failed objects scored in their scene; error rows only for unreadable input."""

import argparse
import csv
import json

import numpy as np
import pytest

from mirascene.assets import AssetLibrary
from mirascene.cli import evaluate
from mirascene.data.config import data_preset
from mirascene.data.generate import generate
from mirascene.formats.cases import find_cases, read_case
from mirascene.formats.glb import write_scene_glb
from mirascene.geometry.types import Sim3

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
    assert list(scenes[0])[:10] == ["scene", "objects", "placed", *COLUMNS]
    assert all(r["placed"] == r["objects"] for r in scenes)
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
    assert doc["summary"]["placed"] == doc["summary"]["objects"] == len(objects)
    assert doc["settings"]["cap_cd"] == 2.0 and doc["settings"]["cap_icp_rot"] == 180.0
    for m in COLUMNS:  # scenes weigh equally
        mean = np.mean([float(r[m]) for r in scenes])
        assert doc["summary"]["means"][m] == pytest.approx(mean)
    table = (out / "metrics.md").read_text().splitlines()
    header = [c.strip() for c in table[0].strip("|").split("|")]
    assert header == ["Scene", "Placed", *PAPER_ORDER]
    n = len(objects)
    first = table[: table.index("")] if "" in table else table  # the occlusion table follows
    assert first[-1].startswith(f"| **Mean (2 scenes)** | {n}/{n} |")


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


def test_workers_give_the_same_tables(data):
    gt, pred, root = data
    one, two = root / "one-worker", root / "two-workers"
    _run("--gt", str(gt), "--pred", str(pred), "--out", str(one), "--quiet")
    _run("--gt", str(gt), "--pred", str(pred), "--out", str(two), "--quiet", "--workers", "2")
    strip = lambda d: [{**s, "seconds": 0} for s in d["scenes"]]
    a = json.loads((one / "metrics.json").read_text())
    b = json.loads((two / "metrics.json").read_text())
    assert strip(a) == strip(b) and a["summary"] == b["summary"] and len(strip(a)) == 2
    assert (one / "metrics.md").read_text() == (two / "metrics.md").read_text()
    with pytest.raises(ValueError, match="--workers must be >= 1"):
        _run("--gt", str(gt), "--pred", str(pred), "--out", str(two), "--workers", "0")


def test_a_failed_object_is_scored_and_only_bad_input_is_an_error_row(data, tmp_path):
    gt, pred, _ = data
    names = [c.name for c in find_cases(gt)]
    objs = read_case(gt / names[0]).objects
    n = len(objs)
    failed = tmp_path / "pred"  # case 0: its last object failed (not in scene.glb)
    glb = failed / names[0] / "scene.glb"
    write_scene_glb(glb, [o.mesh for o in objs[:-1]], [o.pose for o in objs[:-1]])
    poses = {f"object_{k:03d}": {"status": "ok" if k < n - 1 else "failed"} for k in range(n)}
    (glb.parent / "poses.json").write_text(json.dumps(poses))
    (failed / names[1]).mkdir(parents=True)
    (failed / names[1] / "scene.glb").write_bytes((pred / names[1] / "scene.glb").read_bytes())
    out = tmp_path / "out"
    assert _run("--gt", str(gt), "--pred", str(failed), "--out", str(out), "--quiet") == 0
    rows = {r["scene"]: r for r in _rows(out / "scenes.csv")}
    assert rows[names[0]]["error"] == "" and rows[names[1]]["error"] == ""
    assert (rows[names[0]]["placed"], rows[names[0]]["objects"]) == (str(n - 1), str(n))
    assert float(rows[names[0]]["fscore"]) == pytest.approx((n - 1) / n)  # exact but one
    objects = [r for r in _rows(out / "objects.csv") if r["scene"] == names[0]]
    assert [r["placed"] for r in objects] == ["1"] * (n - 1) + ["0"]
    assert (objects[-1]["status"], float(objects[-1]["cd"])) == ("failed", 2.0)
    doc = json.loads((out / "metrics.json").read_text())
    m = len(read_case(gt / names[1]).objects)
    assert (doc["summary"]["scenes"], doc["summary"]["placed"]) == (2, n - 1 + m)
    table = (out / "metrics.md").read_text()
    assert f"| {names[0]} | {n - 1}/{n} |" in table and "Mean (2 scenes)" in table
    assert f"| {n - 1 + m}/{n + m} |" in table and "Not evaluated" not in table
    # an unreadable scene.glb is an error row, and the other scene goes on
    glb.write_bytes(b"not a glb")
    out = tmp_path / "broken"
    assert _run("--gt", str(gt), "--pred", str(failed), "--out", str(out), "--quiet") == 0
    rows = {r["scene"]: r for r in _rows(out / "scenes.csv")}
    assert "scene.glb" in rows[names[0]]["error"] and rows[names[0]]["cd"] == ""
    assert float(rows[names[1]]["fscore"]) == 1.0
    table = (out / "metrics.md").read_text()
    assert "Mean (1 scenes)" in table and f"`{names[0]}`: " in table
    missing = tmp_path / "missing"
    _run("--gt", str(gt), "--pred", str(tmp_path / "nothing"), "--out", str(missing), "--quiet")
    assert all("missing prediction" in r["error"] for r in _rows(missing / "scenes.csv"))


def test_markdown_table_keeps_its_signature():
    """The demo imports ``markdown_table(results, summary, tau)`` and ``format_metric``."""
    from mirascene.evaluate.protocol import ObjectResult, SceneResult, summarize

    def obj(k, placed):
        v = (0.01, 0.9, 0.1, 0.8, 2.0, 0.7, 0.05) if placed else (2.0, 0, 1.0, 0, 180.0, 0, 1.0)
        return ObjectResult(k, f"object_{k:03d}", *v, placed=placed)

    results = [SceneResult("a", 0, (obj(0, True), obj(1, False))), SceneResult("b", 1, error="x")]
    table = evaluate.markdown_table(results, summarize(results), 0.1).splitlines()
    assert table[2] == "| a | 1/2 | 1.0050 | 0.4500 | 0.5500 | 0.4000 | 91.00 | 0.3500 | 0.5250 |"
    assert table[3].startswith("| **Mean (1 scenes)** | 1/2 | **1.0050** |")
    assert evaluate.format_metric("icp_rot", 91.0) == "91.00"
    assert evaluate.format_metric("cd", float("nan")) == "–"


def test_every_setting_is_an_option_that_reaches_the_config():
    """Each field of EvaluationConfig (the robust ICP's nested ones too) is an option, and a
    value given on the command line is the config's value, on top of --protocol's preset."""
    import dataclasses

    from mirascene.evaluate.settings import EvaluationConfig, RobustIcpConfig

    parser = argparse.ArgumentParser()
    evaluate.register(parser.add_subparsers())
    base = ["evaluate", "--pred", "p", "--gt", "g", "--out", "o"]
    flags = {a.dest for a in parser._subparsers._group_actions[0].choices["evaluate"]._actions}
    expected = {f.name for f in dataclasses.fields(EvaluationConfig) if f.name != "icp"}
    expected |= {"icp__" + f.name for f in dataclasses.fields(RobustIcpConfig)}
    assert expected <= flags
    argv = ["--icp-trim", "0.3", "--cap-cd", "1.5", "--no-silhouettes", "--matching", "id"]
    cfg = evaluate.evaluation_config(parser.parse_args([*base, *argv, "--protocol", "release"]))
    release = EvaluationConfig.preset("release")
    assert cfg.icp.trim == 0.3 and cfg.cap_cd == 1.5 and cfg.silhouettes is False
    assert cfg.matching == "id" and cfg.sampler == release.sampler == "release"
    assert cfg.icp.voxel == release.icp.voxel
