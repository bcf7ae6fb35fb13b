"""Resuming keeps the learning-rate schedule: with a rate that decays (lr != final_lr), a run
stopped half-way and resumed logs the learning rate of an uninterrupted run at every step and
ends with its weights, for a pretraining run and for a fine-tuning run initialised from it."""

from __future__ import annotations

from itertools import pairwise

import pytest
import torch

from mirascene.train.checkpoint import WEIGHTS, load_weights
from mirascene.train.loop import DataSpec, lr_factor, train
from mirascene.train.metrics import read_metrics


def _lrs(run) -> list[tuple[int, float]]:
    return [(r["step"], r["lr"]) for r in read_metrics(run) if "lr" in r]


def _check_resume(cfg, model, data, root, init=None) -> None:
    whole = train(cfg, model, data, root / "whole", init=init, progress=False)
    first = train(cfg, model, data, root / "split", init=init, stop_at=2, progress=False)
    assert first.step == 2
    second = train(cfg, model, data, root / "split", init=init, resume=True, progress=False)
    assert whole.step == second.step == cfg.steps

    # the rate decays linearly from lr to final_lr; the resumed steps carry on that line
    expected = [(s, cfg.lr * lr_factor(cfg, s)) for s in range(1, cfg.steps + 1)]
    for run in ("whole", "split"):
        logged = _lrs(root / run)
        assert [s for s, _ in logged] == [s for s, _ in expected], run
        for (_, got), (_, want) in zip(logged, expected):
            assert got == pytest.approx(want, rel=1e-9), run
        rates = [lr for _, lr in logged]
        assert all(a > b for a, b in pairwise(rates)), run
        assert rates[-1] == pytest.approx(cfg.final_lr, rel=1e-9), run

    a, b = load_weights(root / "whole" / WEIGHTS)[0], load_weights(root / "split" / WEIGHTS)[0]
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=1e-6, rtol=0, msg=k)


def test_resume_keeps_a_decaying_rate_in_pretraining_and_finetuning(
    tmp_path, data_dir, micro, micro_cfg
):
    model, data = micro("ccm"), DataSpec(data_dir)
    # a large, steeply decaying rate: a schedule restarted at resume would be plain to see
    pre = micro_cfg("pretrain", steps=4, lr=1e-3, final_lr=1e-4, val_samples=1, ema_decay=0.0)
    assert pre.lr != pre.final_lr and pre.warmup_steps == 0
    _check_resume(pre, model, data, tmp_path / "pretrain")

    # fine-tuning (decays 1e-4 -> 5e-5 by the preset) from the pretrained weights and VAE
    fine = micro_cfg("finetune", steps=4, val_samples=1, ema_decay=0.0)
    assert fine.final_lr < fine.lr
    init = str(tmp_path / "pretrain" / "whole")
    _check_resume(fine, model, data, tmp_path / "finetune", init=init)
