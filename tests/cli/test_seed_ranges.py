"""``--seed`` outside ``[0, 2**63 - 1]`` and ``--steps`` outside ``[1, 1000]`` are one-line
errors (exit status 1) before any work: no predictor is built and nothing is written."""

from __future__ import annotations

import pytest
import torch

from mirascene.cli import main

AUTO = "cuda" if torch.cuda.is_available() else "cpu"
"""What ``--device auto`` resolves to here."""

BAD = [
    ("--seed", "-1"),
    ("--seed", str(2**63)),
    ("--seed", str(2**64 + 5)),
    ("--steps", "0"),
    ("--steps", "1001"),
    ("--steps", "-2"),
]


def _reconstruct(files, out, flag, value):
    masks = sorted(str(p) for p in files.glob("mask_*.png"))
    return [
        *("reconstruct", "--image", str(files / "scene.png"), "--masks", *masks),
        *("--depth", str(files / "depth.npy"), "--intrinsics", str(files / "K.npy")),
        *("--out", str(out), flag, value),
    ]


def _one_line_error(capsys, flag):
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{flag} must be an integer in [" in err
    return err


@pytest.mark.parametrize(("flag", "value"), BAD)
def test_reconstruct_refuses_before_any_work(files, model, capsys, flag, value):
    out = files / "out"
    assert main(_reconstruct(files, out, flag, value)) == 1
    err = _one_line_error(capsys, flag)
    assert value in err
    assert model == []  # no predictor was built
    assert not out.exists() and not list(files.glob(".out.*"))


def test_reconstruct_accepts_the_ends_of_the_ranges(files, model):
    out = files / "out"
    assert main(_reconstruct(files, out, "--seed", str(2**63 - 1)) + ["--steps", "1000"]) == 0
    want = {"checkpoint": None, "seed": 2**63 - 1, "steps": 1000, "layout_temperature": None}
    assert model == [want | {"device": AUTO}]


@pytest.mark.parametrize(("flag", "value"), BAD)
def test_demo_refuses_before_any_work(tmp_path, capsys, flag, value):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), flag, value]) == 1
    _one_line_error(capsys, flag)
    assert not out.exists()


@pytest.mark.parametrize("value", ["-1", str(2**63)])
def test_data_refuses_a_seed_out_of_range(tmp_path, capsys, value):
    out = tmp_path / "data"
    args = ["data", "scenes", "--out", str(out), "--count", "1", "--preset", "tiny"]
    assert main([*args, "--seed", value, "--quiet"]) == 1
    _one_line_error(capsys, "--seed")
    assert not out.exists()
