"""Run-directory round trip and clear errors for corrupted or missing files."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from mirascene.model import CoGenModel, SparseStructureVAE
from mirascene.train import checkpoint as ckpt


def _state(model: torch.nn.Module, step: int = 7):
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    model.zero_grad()
    sum(p.sum() for p in model.parameters()).backward()
    opt.step()
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 0.5)
    state = ckpt.TrainingState(step, 2, 4, opt.state_dict(), sched.state_dict(), ckpt.rng_state())
    return opt, state


@pytest.fixture
def run(tmp_path, micro, micro_cfg):
    torch.manual_seed(0)
    cfg = micro()
    model, vae = CoGenModel(cfg), SparseStructureVAE(cfg.vae)
    _, state = _state(model)
    ema = {k: v.clone() + 1 for k, v in model.state_dict().items()}
    ckpt.save_run(tmp_path / "run", model, cfg, micro_cfg(), state, ema, vae)
    return tmp_path / "run", model, vae, state, ema


def test_round_trip(run, micro, micro_cfg):
    path, model, vae, state, ema = run
    torch.manual_seed(1)
    fresh = CoGenModel(micro())
    fresh_ema = {k: torch.zeros_like(v) for k, v in ema.items()}
    loaded = ckpt.load_run(path, fresh, fresh_ema)
    for k, v in model.state_dict().items():
        assert torch.equal(fresh.state_dict()[k], v), k
        assert torch.equal(fresh_ema[k], ema[k]), k
    assert (loaded.step, loaded.epoch, loaded.position) == (7, 2, 4)
    assert loaded.scheduler == state.scheduler
    a, b = loaded.optimizer["state"], state.optimizer["state"]
    assert a.keys() == b.keys()
    assert all(torch.equal(a[i]["exp_avg"], b[i]["exp_avg"]) for i in a)
    assert ckpt.train_config_of(path) == micro_cfg()
    # the run folder is also a model folder; its vae/ a VAE folder
    again = CoGenModel.from_pretrained(path)
    assert torch.equal(again.state_dict()["type_embedding"], model.state_dict()["type_embedding"])
    vae2 = SparseStructureVAE.from_pretrained(path / ckpt.VAE_DIR)
    assert all(torch.equal(vae2.state_dict()[k], v) for k, v in vae.state_dict().items())


def test_rng_states_restore():
    saved = ckpt.rng_state()
    expect = (torch.rand(3), np.random.rand(3), random.random())
    torch.rand(5), np.random.rand(5), random.random()
    ckpt.set_rng_state(saved)
    got = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(got[0], expect[0]) and np.array_equal(got[1], expect[1])
    assert got[2] == expect[2]


@pytest.mark.parametrize("name", [ckpt.WEIGHTS, ckpt.STATE, ckpt.EMA, ckpt.CONFIG])
def test_missing_file_is_named(run, micro, name):
    path, *_ = run
    (path / name).unlink()
    model = CoGenModel(micro())
    ema = {k: v.clone() for k, v in model.state_dict().items()}
    with pytest.raises(ValueError, match=f"{name} is missing"):
        if name == ckpt.CONFIG:
            ckpt.train_config_of(path)
        else:
            ckpt.load_run(path, model, ema)


@pytest.mark.parametrize("name", [ckpt.WEIGHTS, ckpt.STATE, ckpt.EMA, ckpt.CONFIG])
@pytest.mark.parametrize("damage", ["truncate", "garbage"])
def test_corrupted_file_is_named(run, micro, name, damage):
    path, *_ = run
    target = path / name
    data = target.read_bytes()
    target.write_bytes(data[: len(data) // 2] if damage == "truncate" else b"\x00garbage" * 64)
    model = CoGenModel(micro())
    ema = {k: v.clone() for k, v in model.state_dict().items()}
    with pytest.raises(ValueError, match=f"{name} is corrupted"):
        if name == ckpt.CONFIG:
            ckpt.train_config_of(path)
        else:
            ckpt.load_run(path, model, ema)


def test_weights_of_another_model_or_step(run, micro, micro_cfg):
    path, model, vae, state, _ = run
    with pytest.raises(ValueError, match="does not fit the model"):
        ckpt.load_run(path, CoGenModel(micro("raw")), None)
    # weights of a later save with the state of an earlier one: an interrupted save
    newer = ckpt.TrainingState(8, *list(state.__dict__.values())[1:])
    ckpt.save_run(path, model, micro(), micro_cfg(), newer, None, vae)
    ckpt.save_run(path / "old", model, micro(), micro_cfg(), state, None, vae)
    (path / ckpt.STATE).write_bytes((path / "old" / ckpt.STATE).read_bytes())
    with pytest.raises(ValueError, match="from step 8 but"):
        ckpt.load_run(path, CoGenModel(micro()), None)


def test_state_is_weights_only(run):
    path, *_ = run
    raw = torch.load(path / ckpt.STATE, weights_only=True)
    assert raw["step"] == 7
