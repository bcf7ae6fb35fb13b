"""Training presets, validation of the config and the learning-rate schedule."""

from __future__ import annotations

import dataclasses

import pytest

from mirascene.train import TrainConfig, train_preset
from mirascene.train.loop import lr_factor


def test_paper_preset_holds_the_paper_numbers():
    cfg = train_preset("paper", "pretrain")
    assert (cfg.lr, cfg.betas, cfg.grad_clip, cfg.batch_size) == (1e-4, (0.9, 0.999), 1.0, 4)
    assert cfg.steps == 100_000 and cfg.condition_dropout == 0.1 and cfg.bf16
    ft = train_preset("paper", "finetune")
    assert ft.final_lr == 5e-5
    assert lr_factor(ft, 0) == 1.0
    assert lr_factor(ft, ft.steps) * ft.lr == pytest.approx(5e-5)
    assert lr_factor(ft, ft.steps // 2) * ft.lr == pytest.approx(7.5e-5)
    assert lr_factor(cfg, cfg.steps) == 1.0


def test_warmup():
    cfg = dataclasses.replace(train_preset("tiny"), warmup_steps=4)
    assert [lr_factor(cfg, s) for s in range(4)] == [0.25, 0.5, 0.75, 1.0]


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("stage", "posttrain"),
        ("layout", "mesh"),
        ("steps", 0),
        ("lr", 0.0),
        ("betas", (0.9,)),
        ("ema_decay", 1.0),
        ("condition_dropout", 1.5),
        ("log_every", 0),
        ("warmup_steps", 10**9),
    ],
)
def test_invalid_values_are_rejected(field, value):
    with pytest.raises(ValueError, match=field):
        TrainConfig(**{field: value})


def test_unknown_preset():
    with pytest.raises(ValueError, match="unknown preset"):
        train_preset("huge")
