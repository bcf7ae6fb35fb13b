"""Fixtures of the command tests: one generated case, as loose files, and a stub
``mirascene.reconstruction.predict`` whose predictor is that case's oracle."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
from PIL import Image

from mirascene.depth import load_case_depth
from mirascene.formats.cases import read_case
from mirascene.reconstruction.pipeline import OraclePredictor


@pytest.fixture(scope="module")
def source(generated_case):
    """The generated one-scene case (tests/conftest.py): its folder, the case and its depth."""
    return generated_case, read_case(generated_case), load_case_depth(generated_case)


@pytest.fixture
def files(source, tmp_path):
    """The case as loose files: scene.png, mask_NNN.png, depth.npy (NaN where invalid), K.npy."""
    _, case, depth = source
    Image.fromarray(case.image).save(tmp_path / "scene.png")
    for k, m in enumerate(case.masks):
        Image.fromarray(m.astype(np.uint8) * 255).save(tmp_path / f"mask_{k:03d}.png")
    np.save(tmp_path / "depth.npy", np.where(depth.valid, depth.depth, np.nan))
    np.save(tmp_path / "K.npy", depth.camera.intrinsics)
    return tmp_path


@pytest.fixture
def model(source, monkeypatch):
    """A stub ``mirascene.reconstruction.predict`` whose ``load_predictor`` returns the case's
    oracle."""
    _, case, depth = source
    calls = []

    def load_predictor(checkpoint=None, **kwargs):
        calls.append({"checkpoint": checkpoint} | kwargs)
        return OraclePredictor(
            [o.mesh for o in case.objects],
            [o.pose for o in case.objects],
            depth,
            occupancy_resolution=32,
        )

    stub = types.ModuleType("mirascene.reconstruction.predict")
    stub.load_predictor = load_predictor
    monkeypatch.setitem(sys.modules, "mirascene.reconstruction.predict", stub)
    return calls
