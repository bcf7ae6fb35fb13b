"""The end-to-end demo with a seeded random-weight tiny model: it renders unseen families,
reconstructs with the model and the oracle, evaluates both, and a second run loads every stage
from the cache and reproduces the files."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mirascene.cli import main
from mirascene.data.dataset import SampleDataset
from mirascene.demos.scene import FALLBACK_FAMILIES, held_out_families, run_demo
from mirascene.evaluate.protocol import EvaluationConfig
from mirascene.formats.cases import read_case
from mirascene.model import tiny
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE

FAST = EvaluationConfig(samples=2048, emd_samples=128)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    root = tmp_path_factory.mktemp("random-tiny")
    torch.manual_seed(0)
    cfg = tiny()
    model = CoGenModel(cfg)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():  # zero-initialised output heads would make every CCM zero
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.05)
    model.save_pretrained(root)
    SparseStructureVAE(cfg.vae).save_pretrained(root / "vae")
    (root / "training.json").write_text(json.dumps({"held_out_families": ["mug", "bowl"]}))
    return root


def test_held_out_families_come_from_the_checkpoint(checkpoint, tmp_path):
    assert held_out_families(checkpoint) == ("mug", "bowl")
    assert held_out_families(tmp_path) == FALLBACK_FAMILIES


def test_demo_end_to_end_and_cached_rerun(checkpoint, tmp_path):
    demo = run_demo(tmp_path, seed=2, checkpoint=checkpoint, evaluation=FAST)
    case = read_case(demo.case)
    views = SampleDataset(demo.case.parent.parent)  # the rendered view's training samples
    assert {views.sample(i).family for i in range(len(views))} <= {"mug", "bowl"}
    model, oracle = demo.runs
    assert (model.name, oracle.name) == ("model", "oracle")
    assert model.objects == oracle.objects == len(case.objects)
    # the oracle's CCM is exact: every object is placed, and placed well
    assert oracle.reconstructed == oracle.objects and oracle.result.error is None
    assert oracle.result.mean("iou_3d") > 0.5
    for run in demo.runs:
        for name in ("poses.json", "overlay.png", "novel.png", "report.json"):
            assert (run.out / name).is_file(), name
        # a random model's CCMs rarely admit a fit: a scene.glb only when something was placed
        assert (run.out / "scene.glb").is_file() == (run.reconstructed > 0)
        poses = json.loads((run.out / "poses.json").read_text())
        assert len(poses) == run.objects
        assert sum(p["status"] == "ok" for p in poses.values()) == run.reconstructed
        for p in poses.values():
            if p["status"] == "ok":  # a similarity: M[:3, :3] = s R
                m = np.array(p["matrix"])[:3, :3]
                s = np.cbrt(np.linalg.det(m))
                np.testing.assert_allclose(m @ m.T, s * s * np.eye(3), atol=1e-6)
    first = {r.name: (r.out / "poses.json").read_text() for r in demo.runs}

    again = run_demo(tmp_path, seed=2, checkpoint=checkpoint, evaluation=FAST)
    for run in again.runs:
        stages = json.loads((run.out / "report.json").read_text())["stages"]
        assert all(s["computed"] == [] for s in stages.values()), stages
        assert (run.out / "poses.json").read_text() == first[run.name]


def test_demo_command_prints_the_metrics_table(checkpoint, tmp_path, capsys):
    args = ["demo", "--out", str(tmp_path), "--checkpoint", str(checkpoint), "--seed", "3"]
    assert main([*args, "--no-oracle", "--samples", "1024"]) == 0
    text = capsys.readouterr().out
    assert "3D-IoU" in text and "| model (" in text and "oracle" not in text.split("|")[-1]
    assert str(tmp_path / "model" / "overlay.png") in text


def test_demo_with_a_missing_checkpoint_fails_clearly(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--checkpoint", str(tmp_path / "none")]) != 0
    assert "does not exist" in capsys.readouterr().err
