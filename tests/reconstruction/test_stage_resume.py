"""Predictions are cached object by object as they finish: a ``predict`` stage that fails on
object 2 of 3, or a ``mira-scene reconstruct`` killed (SIGKILL) there, keeps objects 0 and 1,
and the rerun calls the predictor for the missing object only and writes what a clean run
writes."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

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

CONFIG = ReconstructionConfig(ccm_resolution=32)


@pytest.fixture(scope="module")
def case_dir(tmp_path_factory):
    """A generated case of exactly three objects."""
    out = tmp_path_factory.mktemp("three")
    cfg = replace(data_preset("tiny"), scene_objects=(3, 3))
    generate("scenes", out, 1, cfg, AssetLibrary(sources=("procedural",)), seed=3, progress=False)
    return find_cases(out / "cases")[0]


class Counting:
    """The case's oracle, recording the object of every call; raises on ``fail_on``."""

    def __init__(self, oracle: OraclePredictor, fail_on: int | None = None) -> None:
        self.oracle, self.fail_on, self.calls = oracle, fail_on, []

    def fingerprint(self) -> str:
        return self.oracle.fingerprint()

    def __call__(self, scene, crop, index):
        self.calls.append(index)
        if index == self.fail_on:
            raise RuntimeError(f"predictor died on object {index}")
        return self.oracle(scene, crop, index)


def _scene_and_oracle(case_dir):
    case, depth = read_case(case_dir), load_case_depth(case_dir)
    oracle = OraclePredictor(
        [o.mesh for o in case.objects],
        [o.pose for o in case.objects],
        depth,
        occupancy_resolution=16,
    )
    return SceneInput(case.image, case.masks, depth), oracle


def test_a_predict_that_fails_on_object_2_keeps_objects_0_and_1(case_dir, tmp_path):
    scene, oracle = _scene_and_oracle(case_dir)
    assert len(scene.masks) == 3
    cache = tmp_path / "stages"
    failing = Counting(oracle, fail_on=2)
    with pytest.raises(RuntimeError, match="object 2"):
        Reconstructor(failing, CONFIG, cache_dir=cache)(scene)
    assert failing.calls == [0, 1, 2]
    manifest = json.loads((cache / "manifest.json").read_text())
    assert [n for n, st in sorted(manifest["objects"].items()) if "predict" in st] == ["000", "001"]

    again = Counting(oracle)
    rec = Reconstructor(again, CONFIG, cache_dir=cache)(scene)
    assert again.calls == [2]  # only the missing object is predicted
    assert rec.stages["predict"]["computed"] == [2] and rec.stages["predict"]["cached"] == [0, 1]
    # the same scene as one run without any cache
    clean = Reconstructor(Counting(oracle), CONFIG)(scene)
    for a, b in zip(rec.objects, clean.objects, strict=True):
        assert a.status == b.status == "ok"
        np.testing.assert_array_equal(a.fit.transform.matrix, b.fit.transform.matrix)
        np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(rec.ccms, clean.ccms)


KILL_ON_LAST = """
import os, signal, sys
from mirascene.cli import main
from mirascene.reconstruction import pipeline

real = pipeline.OraclePredictor.__call__
count = int(sys.argv[1])

def dies_on_last(self, scene, crop, index):
    if index == count - 1:
        os.kill(os.getpid(), signal.SIGKILL)  # a kill in the middle of the predict stage
    return real(self, scene, crop, index)

pipeline.OraclePredictor.__call__ = dies_on_last
main(sys.argv[2:])
"""


def _args(case_dir, out):
    return [
        *("reconstruct", str(case_dir), "--out", str(out), "--oracle"),
        *("--ccm-resolution", "32", "--occupancy-resolution", "16"),
    ]


def test_a_reconstruct_killed_during_predict_keeps_the_finished_objects(
    case_dir, tmp_path, monkeypatch
):
    out = tmp_path / "out"
    code = [sys.executable, "-c", KILL_ON_LAST, "3", *_args(case_dir, out)]
    killed = subprocess.run(code, capture_output=True, text=True, timeout=300)
    assert killed.returncode == -9, killed.stderr
    assert not out.exists()  # nothing half written in OUT's place ...
    (stale,) = tmp_path.glob(".out.tmp-*")  # ... the killed run's folder, with its cache
    predicted = sorted(p.parent.name for p in (stale / "stages").glob("object_*/predict.*"))
    assert predicted == ["object_000", "object_001"]

    calls = []
    real = OraclePredictor.__call__

    def counting(self, scene, crop, index):
        calls.append(index)
        return real(self, scene, crop, index)

    monkeypatch.setattr(OraclePredictor, "__call__", counting)
    assert main(_args(case_dir, out)) == 0
    assert calls == [2]
    report = json.loads((out / "report.json").read_text())
    assert report["stages"]["predict"] | {"seconds": 0} == {
        "seconds": 0,
        "computed": [2],
        "cached": [0, 1],
    }
    assert list(tmp_path.glob(".out.*")) == []
    clean = tmp_path / "clean"
    assert main(_args(case_dir, clean)) == 0
    for name in ("poses.json", "scene.glb", "pcm.npy", "ccm/002.npy", "objects/000.glb"):
        assert (out / name).read_bytes() == (clean / name).read_bytes(), name
