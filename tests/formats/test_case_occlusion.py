"""``gt/occlusion.json``: exact round trip, a missing file reads as None, a bad one is an error
naming the file, and CaseData checks its rates."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mirascene.formats.cases import CaseData
from mirascene.formats.occlusion import occlusion_json, read_occlusion


def test_round_trip_and_missing(tmp_path):
    path = tmp_path / "occlusion.json"
    rates = np.array([0.0, 0.1 + 0.2, 1.0], np.float32)
    path.write_text(occlusion_json(rates))
    assert read_occlusion(path, 3) == tuple(float(r) for r in rates)
    assert json.loads(path.read_text())["objects"]["object_001"] == float(rates[1])
    assert read_occlusion(tmp_path / "none.json", 3) is None


@pytest.mark.parametrize(
    "text",
    [
        "{not json",
        '{"objects": {"object_000": 0.5}}',  # too few objects
        '{"objects": {"object_000": 0.5, "object_001": 1.5}}',
        '{"objects": {"object_000": 0.5, "object_001": "x"}}',
    ],
)
def test_bad_files_name_the_file(tmp_path, text):
    path = tmp_path / "occlusion.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"occlusion\.json"):
        read_occlusion(path, 2)


def test_case_checks_its_rates():
    image, masks = np.zeros((4, 4, 3), np.uint8), np.ones((2, 4, 4), bool)
    kw = dict(depth=None, pcm=None, valid=None, camera=None)
    assert CaseData(image, masks, **kw, occlusion=[0.25, 0.0]).occlusion == (0.25, 0.0)
    with pytest.raises(ValueError, match="2 masks"):
        CaseData(image, masks, **kw, occlusion=(0.25,))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        CaseData(image, masks, **kw, occlusion=(0.25, -0.1))
