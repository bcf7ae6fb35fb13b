"""One reader of model folders (:mod:`mirascene.model.checkpoint`) for ``from_pretrained``,
inference and training: a run folder loads exactly through all three, errors name the file,
and nothing is unpickled."""

from __future__ import annotations

import json
import os

import pytest
import torch
from safetensors import safe_open

from mirascene.model import CoGenModel, SparseStructureVAE
from mirascene.model import checkpoint as mc
from mirascene.reconstruction.predict import load_checkpoint
from mirascene.train import checkpoint as tc
from mirascene.train import train_preset


def _same_state(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.fixture
def run(tmp_path, micro, perturbed):
    """A run folder as training writes it (step 11, with EMA and the VAE)."""
    torch.manual_seed(0)
    cfg = micro()
    model, vae = perturbed(CoGenModel(cfg), seed=1), perturbed(SparseStructureVAE(cfg.vae), 2)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1.0)
    state = tc.TrainingState(11, 0, 0, opt.state_dict(), sched.state_dict(), tc.rng_state())
    ema = {k: v.clone() for k, v in model.state_dict().items()}
    train = train_preset("tiny", "pretrain", "ccm")
    tc.save_run(tmp_path / "run", model, cfg, train, state, ema, vae)
    return tmp_path / "run", model, vae


def test_training_names_are_the_model_readers():
    assert tc.CONFIG == mc.CONFIG_NAME == "config.json"
    assert tc.WEIGHTS == mc.WEIGHTS_NAME == "model.safetensors"
    assert tc.VAE_DIR == mc.VAE_DIR == "vae"
    assert tc.load_weights is mc.load_weights
    assert tc.load_model_weights is mc.load_model_weights


def test_a_run_loads_exactly_through_every_reader(run, micro):
    path, model, vae = run
    assert _same_state(CoGenModel.from_pretrained(path), model)
    assert _same_state(SparseStructureVAE.from_pretrained(path / mc.VAE_DIR), vae)
    loaded, loaded_vae = load_checkpoint(path)
    assert _same_state(loaded, model) and _same_state(loaded_vae, vae)
    assert loaded.config == model.config and loaded_vae.config == vae.config
    assert tc.model_config_of(path, type(model.config)) == model.config
    fresh = CoGenModel(micro())
    assert mc.load_model_weights(fresh, path / mc.WEIGHTS_NAME) == 11
    assert _same_state(fresh, model)
    with safe_open(os.fspath(path / tc.EMA), "pt") as f:
        assert f.metadata() == {"class": "CoGenModel", "config_class": "ModelConfig", "step": "11"}
    body = mc.read_config(path, ("train",))
    assert body["class"] == "CoGenModel" and body["train"]["stage"] == "pretrain"


def test_save_pretrained_records_no_step_and_loads_back(tmp_path, micro, perturbed):
    model = perturbed(CoGenModel(micro()), seed=3)
    model.save_pretrained(tmp_path)
    body = json.loads((tmp_path / mc.CONFIG_NAME).read_text())
    assert set(body) == {"class", "config_class", "config"}
    assert mc.load_model_weights(CoGenModel(micro()), tmp_path / mc.WEIGHTS_NAME) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json", "model.safetensors"]


def test_from_pretrained_errors_name_the_file(run, tmp_path):
    path, model, _ = run
    with pytest.raises(ValueError, match=r"empty.config\.json is missing"):
        CoGenModel.from_pretrained(tmp_path / "empty")
    with pytest.raises(ValueError, match="holds a 'CoGenModel', not a SparseStructureVAE"):
        SparseStructureVAE.from_pretrained(path)
    (path / mc.WEIGHTS_NAME).write_bytes(b"\x00not a safetensors file" * 4)
    with pytest.raises(ValueError, match=r"model\.safetensors is corrupted"):
        CoGenModel.from_pretrained(path)
    other_dir = tmp_path / "other"
    other_dir.mkdir()
    state = dict(model.state_dict())
    state.pop(next(iter(state)))  # one tensor short of the model
    mc.save_weights(other_dir / mc.WEIGHTS_NAME, state, {})
    (other_dir / mc.CONFIG_NAME).write_text((path / mc.CONFIG_NAME).read_text())
    with pytest.raises(ValueError, match="does not fit the model"):
        CoGenModel.from_pretrained(other_dir)
    (path / mc.CONFIG_NAME).write_text('{"class": "CoGenModel"}')
    with pytest.raises(ValueError, match=r"config\.json is corrupted: KeyError"):
        CoGenModel.from_pretrained(path)


class _Payload:
    """Unpickling this creates a folder: proof that a pickle was executed."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (self.marker,))


def test_a_pickled_weights_file_is_refused_unexecuted(run, tmp_path):
    path, _, _ = run
    marker = tmp_path / "payload-ran"
    torch.save({"weight": _Payload(os.fspath(marker))}, path / mc.WEIGHTS_NAME)
    with pytest.raises(ValueError, match="corrupted"):
        CoGenModel.from_pretrained(path)
    with pytest.raises(ValueError, match="corrupted"):
        load_checkpoint(path)
    assert not marker.exists()
