"""``mira-scene train``: the three stages chained through their run directories, and resume."""

from __future__ import annotations

import argparse

import pytest

from mirascene.commands import train as command
from mirascene.model import CoGenModel
from mirascene.train.checkpoint import train_config_of


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    command.register(parser.add_subparsers(dest="command"))
    return parser


def _run(*argv: str) -> int:
    args = _parser().parse_args(["train", *argv])
    return args.run(args)


def test_stages_chain_and_resume(tmp_path, new_data, capsys):
    data = new_data(tmp_path / "data", count=3, preset="tiny")
    common = ["--preset", "tiny", "--data", data, "--batch-size", "2", "--quiet"]
    common += ["--val-samples", "1", "--val-sampling-steps", "1", "--steps", "1"]
    assert _run(*common, "--stage", "vae", "--out", str(tmp_path / "vae")) == 0
    pre = ["--stage", "pretrain", "--out", str(tmp_path / "pre"), "--vae", str(tmp_path / "vae")]
    assert _run(*common, *pre) == 0
    ft = ["--stage", "finetune", "--out", str(tmp_path / "ft"), "--init", str(tmp_path / "pre")]
    assert _run(*common, *ft) == 0
    cfg = train_config_of(tmp_path / "ft")
    assert (cfg.stage, cfg.final_lr, cfg.steps) == ("finetune", 5e-5, 1)
    assert _run(*common[:-1], "2", "--out", str(tmp_path / "ft"), "--resume") == 0
    assert train_config_of(tmp_path / "ft").steps == 2
    assert CoGenModel.from_pretrained(tmp_path / "ft").config.layout.kind == "ccm"
    out = capsys.readouterr().out
    assert "finetune: 2 steps" in out and "pose_iou" in out


def test_bad_stage_is_a_clear_error(tmp_path, new_data):
    data = new_data(tmp_path / "data", count=3, preset="tiny")
    with pytest.raises(ValueError, match="stage"):
        _run("--preset", "tiny", "--data", data, "--out", str(tmp_path / "r"), "--stage", "x")
