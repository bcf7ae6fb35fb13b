"""``mira-scene train``: the three stages chained through their run directories, and resume."""

from __future__ import annotations

import argparse
import dataclasses

import pytest
import torch
from transformers import Dinov2Config, Dinov2Model

from mirascene.cli import train as command
from mirascene.model import CoGenModel, EncoderConfig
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


def _save_small_dinov2(folder) -> Dinov2Model:
    """A random 2 x 32 x 2 ViT (patch 14 at 28 px), perturbed, saved as a local snapshot."""
    torch.manual_seed(7)
    small = Dinov2Config(
        hidden_size=32, num_hidden_layers=2, num_attention_heads=2, patch_size=14, image_size=28
    )
    model = Dinov2Model(small).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.1 * torch.randn_like(p))
    model.save_pretrained(folder)
    return model


def test_dinov2_weights_reach_the_trained_run(tmp_path, new_data, micro, monkeypatch):
    reference = _save_small_dinov2(tmp_path / "dinov2")
    encoder = EncoderConfig(
        kind="dinov2", image_size=28, patch_size=14, hidden_size=32, layers=2, heads=2
    )
    presets = command._configs

    def micro_dinov2(args):  # the micro model with a small DINOv2 instead of a preset's
        train_config, _ = presets(args)
        return train_config, dataclasses.replace(micro(), encoder=encoder)

    monkeypatch.setattr(command, "_configs", micro_dinov2)
    data = new_data(tmp_path / "data", count=3)
    common = ["--preset", "tiny", "--data", data, "--batch-size", "2", "--quiet", "--steps", "1"]
    common += ["--val-samples", "1", "--val-sampling-steps", "1", "--stage", "pretrain"]
    run = tmp_path / "pre"
    assert _run(*common, "--out", str(run), "--dinov2", str(tmp_path / "dinov2")) == 0
    trained = CoGenModel.from_pretrained(run)  # what inference loads: no folder needed
    assert trained.config.encoder == encoder
    state, expected = trained.encoder.model.state_dict(), reference.state_dict()
    assert state.keys() == expected.keys()
    for k, v in expected.items():  # loaded, and not moved by the step (frozen)
        assert torch.equal(state[k], v), k

    folder = ["--dinov2", str(tmp_path / "dinov2")]
    with pytest.raises(ValueError, match="--dinov2 with --init"):
        _run(*common, "--out", str(tmp_path / "ft"), "--init", str(run), *folder)
    with pytest.raises(ValueError, match="--dinov2 with --resume"):
        _run(*common, "--out", str(run), "--resume", *folder)
    with pytest.raises(ValueError, match="stage 'vae' has no image encoder"):
        _run(*common, "--stage", "vae", "--out", str(tmp_path / "vae"), *folder)
    missing = tmp_path / "nowhere"
    with pytest.raises(ValueError, match=f"{missing} does not exist"):
        _run(*common, "--out", str(tmp_path / "r"), "--dinov2", str(missing))


def test_dinov2_weights_of_another_size_are_refused_before_training(tmp_path):
    _save_small_dinov2(tmp_path / "dinov2")
    args = ["--data", str(tmp_path / "no-data"), "--out", str(tmp_path / "r")]
    args += ["--stage", "pretrain", "--dinov2", str(tmp_path / "dinov2")]
    with pytest.raises(ValueError, match="hidden_size: folder 32, model 1024"):
        _run("--preset", "paper", *args)  # ViT-L/14 at 518 px
    with pytest.raises(ValueError, match=r"need encoder kind 'dinov2'.*'conv'"):
        _run("--preset", "tiny", *args)
