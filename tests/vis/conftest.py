"""Fixtures of the vis tests: a generated one-scene case and its oracle reconstruction, once
with every object placed and once with one object's mask emptied (that object fails)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PIL import Image

from mirascene.cli import main

FAILED = 2
"""The object whose mask is emptied in ``failed_recon``."""


@pytest.fixture(scope="session")
def vis_case(generated_case):
    """The generated one-scene case folder of tests/conftest.py."""
    return generated_case


@pytest.fixture(scope="session")
def vis_recon(vis_case, tmp_path_factory):
    """The oracle reconstruction of ``vis_case`` (every object placed)."""
    out = tmp_path_factory.mktemp("vis_recon") / "out"
    assert main(["reconstruct", str(vis_case), "--oracle", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="session")
def failed_recon(vis_case, tmp_path_factory):
    """The oracle reconstruction of ``vis_case`` with object ``FAILED``'s mask emptied."""
    root = tmp_path_factory.mktemp("vis_failed")
    case = root / "case"
    shutil.copytree(vis_case, case)
    mask = case / "input" / f"mask_{FAILED:03d}.png"
    size = Image.open(mask).size
    Image.fromarray(np.zeros(size[::-1], np.uint8)).save(mask)
    assert main(["reconstruct", str(case), "--oracle", "--out", str(root / "out")]) == 0
    return root / "out"


@pytest.fixture(scope="session")
def failed_name() -> str:
    """The node name of the object that fails in ``failed_recon``."""
    return f"object_{FAILED:03d}"
