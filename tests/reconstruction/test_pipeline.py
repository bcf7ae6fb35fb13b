"""The Reconstructor end to end in oracle mode: exact layout through `mira-scene evaluate`,
every output written, failures per object, and clear errors for bad input."""

import json

import numpy as np
import pytest
from PIL import Image

from mirascene.assets import AssetLibrary
from mirascene.cli import main
from mirascene.data.config import data_preset
from mirascene.data.generate import generate
from mirascene.depth import load_case_depth
from mirascene.formats.cases import find_cases, read_case
from mirascene.reconstruction.pipeline import (
    OraclePredictor,
    ReconstructionConfig,
    Reconstructor,
    SceneInput,
)


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipe")
    generate(
        "scenes",
        out,
        2,
        data_preset("tiny"),
        AssetLibrary(sources=("procedural",)),
        seed=3,
        progress=False,
    )
    return out / "cases"


def _evaluate(gt, pred, out):
    assert (
        main(
            [
                "evaluate",
                "--gt",
                str(gt),
                "--pred",
                str(pred),
                "--out",
                str(out),
                "--samples",
                "2048",
                "--emd-samples",
                "256",
                "--quiet",
            ]
        )
        == 0
    )
    return json.loads((out / "metrics.json").read_text())  # also checks it is valid JSON


def test_oracle_reconstruction_scores_perfect_layout(cases, tmp_path):
    pred = tmp_path / "pred"
    assert (
        main(
            [
                "reconstruct",
                str(cases),
                "--out",
                str(pred),
                "--oracle",
                "--ccm-resolution",
                "64",
                "--occupancy-resolution",
                "32",
            ]
        )
        == 0
    )
    for case in find_cases(cases):
        d = pred / case.name
        for name in (
            "scene.glb",
            "poses.json",
            "report.json",
            "overlay.png",
            "novel.png",
            "pcm.npy",
            "depth.png",
            "ccm/000.npy",
            "ccm/000.png",
            "objects/000.glb",
        ):
            assert (d / name).is_file(), name
        poses = json.loads((d / "poses.json").read_text())
        assert all(p["status"] == "ok" for p in poses.values())
    _evaluate(cases, pred, tmp_path / "eval")
    mean_row = (tmp_path / "eval" / "metrics.md").read_text().strip().splitlines()[-1]
    cells = [c.strip("* ") for c in mean_row.split("|")[1:-1]]
    iou = float(cells[5])  # Scene | Objects | CD | FS | EMD | 3D-IoU | ...
    assert iou >= 0.95


def test_one_empty_mask_fails_alone(cases):
    case_dir = find_cases(cases)[0]
    case, depth = read_case(case_dir), load_case_depth(case_dir)
    masks = case.masks.copy()
    masks[1] = False
    pred = OraclePredictor(
        [o.mesh for o in case.objects],
        [o.pose for o in case.objects],
        depth,
        occupancy_resolution=16,
    )
    rec = Reconstructor(pred, ReconstructionConfig(ccm_resolution=32))(
        SceneInput(case.image, masks, depth)
    )
    assert rec.objects[1].status == "failed" and "empty" in rec.objects[1].message
    assert all(o.status == "ok" for k, o in enumerate(rec.objects) if k != 1)


def test_bad_input_is_reported(cases, tmp_path, capsys):
    case_dir = find_cases(cases)[0]
    case, depth = read_case(case_dir), load_case_depth(case_dir)
    with pytest.raises(ValueError, match="masks are"):
        SceneInput(case.image, case.masks[:, :-1], depth)
    assert main(["reconstruct", "--image", "x.png", "--out", str(tmp_path / "x")]) == 1
    assert "--masks" in capsys.readouterr().err
    broken = tmp_path / "broken"
    import shutil

    shutil.copytree(case_dir, broken)
    Image.fromarray(np.full((8, 8), 128, np.uint8)).save(broken / "input" / "mask_000.png")
    assert main(["reconstruct", str(broken), "--out", str(tmp_path / "y"), "--oracle"]) == 1
    assert "mask_000.png" in capsys.readouterr().err
