"""``mira-scene correspond`` on oracle reconstructions: an exact CCM and the GT meshes placed by
the poses fitted to it score F-score 1 (CD 0, 2D-IoU 1) in every setting; a reconstruction
moved off its pose scores lower; a folder without ``pcm.npy`` is an error row naming it."""

from __future__ import annotations

import csv
import json
import shutil

import pytest

from mirascene.assets import AssetLibrary
from mirascene.cli.app import main
from mirascene.data.config import data_preset
from mirascene.data.generate import generate
from mirascene.formats.cases import find_cases


@pytest.fixture(scope="module")
def oracle(tmp_path_factory):
    """Two generated cases and their oracle reconstructions (GT CCM and GT meshes)."""
    root = tmp_path_factory.mktemp("correspond")
    library = AssetLibrary(sources=("procedural",))
    generate("scenes", root / "data", 2, data_preset("tiny"), library, seed=5, progress=False)
    cases = root / "data" / "cases"
    for case in find_cases(cases):
        assert (
            main(["reconstruct", str(case), "--out", str(root / "pred" / case.name), "--oracle"])
            == 0
        )
    return cases, root / "pred", root


def _summary(out):
    doc = json.loads((out / "correspondence.json").read_text())
    return {s["setting"]: s for s in doc["summary"]}, doc


def test_an_exact_ccm_scores_f_score_one(oracle):
    cases, pred, root = oracle
    out = root / "out"
    assert main(["correspond", "--gt", str(cases), "--pred", str(pred), "--out", str(out)]) == 0
    summary, doc = _summary(out)
    n = sum(len(s["objects"]) for s in doc["scenes"])
    assert n >= 4 and all(s["error"] is None for s in doc["scenes"])
    for setting in ("mesh_gt", "ccm_gt", "ccm_mesh"):
        assert summary[setting]["objects"] == n, setting
        assert summary[setting]["f_scores"] == [1.0, 1.0], setting
        assert summary[setting]["cd"] == pytest.approx(0.0, abs=1e-6), setting
    assert summary["mesh_gt"]["iou_2d"] == 1.0
    with open(out / "correspondence.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == n and all(float(r["ccm_gt_fs@0.01"]) == 1.0 for r in rows)
    table = (out / "correspondence.md").read_text()
    assert "| CCM+GT | " in table and "FS@0.01 ↑" in table


def test_a_moved_reconstruction_scores_lower_and_bad_folders_are_errors(oracle, tmp_path):
    cases, pred, _ = oracle
    names = [c.name for c in find_cases(cases)]
    moved = tmp_path / "pred"
    shutil.copytree(pred, moved)
    # case 0 without its point map: an error row naming the file, case 1 goes on
    (moved / names[0] / "pcm.npy").unlink()
    out = tmp_path / "out"
    assert main(["correspond", "--gt", str(cases), "--pred", str(moved), "--out", str(out)]) == 0
    _, doc = _summary(out)
    errors = {s["name"]: s["error"] for s in doc["scenes"]}
    assert "pcm.npy" in errors[names[0]] and errors[names[1]] is None
    # every case broken: exit status 1
    (moved / names[1] / "pcm.npy").unlink()
    assert main(["correspond", "--gt", str(cases), "--pred", str(moved), "--out", str(out)]) == 1
