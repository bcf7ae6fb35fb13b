"""A damaged checkpoint is refused at load with one line naming the file: a SHA-256 that differs
from ``checksums.json`` (a flipped byte, weights replaced by a random init), NaN or inf weights,
and a ``config.json`` whose ``config`` is null or holds a value of the wrong type (never a
``TypeError`` from inside a model)."""

from __future__ import annotations

import hashlib
import json
import shutil

import pytest
import torch

from mirascene.model import CoGenModel, SparseStructureVAE
from mirascene.model import checkpoint as mc
from mirascene.reconstruction.predict import load_checkpoint


@pytest.fixture
def ckpt(tmp_path, micro, perturbed):
    """A micro checkpoint (model + VAE) with its ``checksums.json``."""
    torch.manual_seed(0)
    cfg = micro()
    perturbed(CoGenModel(cfg), seed=1).save_pretrained(tmp_path / "ckpt")
    perturbed(SparseStructureVAE(cfg.vae), seed=2).save_pretrained(tmp_path / "ckpt" / "vae")
    mc.write_checksums(tmp_path / "ckpt")
    return tmp_path / "ckpt"


def test_checksums_are_the_sha256_of_the_files(ckpt):
    body = json.loads((ckpt / mc.CHECKSUMS_NAME).read_text())
    assert body["algorithm"] == "sha256"
    assert set(body["files"]) == set(mc.CHECKED_FILES)
    for rel, digest in body["files"].items():
        assert digest == hashlib.sha256((ckpt / rel).read_bytes()).hexdigest()
    assert mc.verify_checksums(ckpt) == body["files"]
    load_checkpoint(ckpt)  # and the folder loads


def _flip_a_byte(path, offset_from_end=100):
    data = bytearray(path.read_bytes())
    data[-offset_from_end] ^= 0x01  # inside the tensor data (the header is at the start)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("rel", ["model.safetensors", "vae/model.safetensors"])
def test_a_flipped_bit_in_the_weights_is_refused_naming_the_file(ckpt, rel):
    _flip_a_byte(ckpt / rel)
    with pytest.raises(ValueError, match=rf"{rel}.*SHA-256") as err:
        load_checkpoint(ckpt)
    assert "\n" not in str(err.value)


def test_weights_replaced_by_a_random_init_are_refused(ckpt, micro):
    CoGenModel(micro()).save_pretrained(ckpt)  # same config, fresh random weights
    with pytest.raises(ValueError, match=r"model\.safetensors is damaged or was replaced"):
        load_checkpoint(ckpt)


def test_a_bad_checksums_file_is_refused(ckpt, tmp_path):
    path = ckpt / mc.CHECKSUMS_NAME
    body = json.loads(path.read_text())
    body["files"]["../elsewhere.bin"] = "0" * 64
    path.write_text(json.dumps(body))
    with pytest.raises(ValueError, match=r"outside"):
        mc.verify_checksums(ckpt)
    path.write_text("{not json")
    with pytest.raises(ValueError, match=r"checksums\.json is corrupted"):
        load_checkpoint(ckpt)
    path.write_text(json.dumps({"algorithm": "sha256", "files": {"config.json": "0" * 64}}))
    with pytest.raises(ValueError, match=r"lists no SHA-256 of model\.safetensors"):
        load_checkpoint(ckpt)
    path.unlink()
    assert mc.verify_checksums(ckpt) is None  # optional for a folder of one's own ...
    with pytest.raises(ValueError, match=r"checksums\.json is missing"):
        mc.verify_checksums(ckpt, required=True)  # ... required of the shipped one


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_weights_are_refused_naming_the_file_and_tensor(tmp_path, micro, bad):
    model = CoGenModel(micro())
    name, param = next(iter(model.named_parameters()))
    with torch.no_grad():
        param.view(-1)[3] = bad
    model.save_pretrained(tmp_path)  # no checksums.json: the finiteness check alone
    with pytest.raises(ValueError, match=rf"model\.safetensors: tensor '{name}'.*non-finite"):
        CoGenModel.from_pretrained(tmp_path)
    with pytest.raises(ValueError, match="non-finite"):
        mc.load_weights(tmp_path / mc.WEIGHTS_NAME)


def _edit_config(folder, edit):
    path = folder / mc.CONFIG_NAME
    body = json.loads(path.read_text())
    edit(body)
    path.write_text(json.dumps(body))


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda b: b.update(config=None), "config"),
        (lambda b: b.update(config="tiny"), "config"),
        (lambda b: b["config"]["transformer"].update(width="abc"), "config.transformer.width"),
        (lambda b: b["config"]["transformer"].update(width=True), "config.transformer.width"),
        (lambda b: b["config"]["transformer"].update(width=None), "config.transformer.width"),
        (lambda b: b["config"]["flow"].update(steps="abc"), "config.flow.steps"),
        (lambda b: b["config"]["flow"].update(shift="1.0"), "config.flow.shift"),
        (lambda b: b["config"]["vae"].update(channels="abc"), "config.vae.channels"),
        (lambda b: b["config"]["vae"].update(channels=[8, "x"]), r"config.vae.channels\[1\]"),
        (lambda b: b["config"].update(vae=[1, 2]), "config.vae"),
        (lambda b: b["config"]["transformer"].update(qk_norm="yes"), "config.transformer.qk_norm"),
    ],
)
def test_a_config_field_of_the_wrong_type_is_one_line_naming_file_and_field(
    tmp_path, micro, edit, field
):
    CoGenModel(micro()).save_pretrained(tmp_path)
    _edit_config(tmp_path, edit)
    for load in (CoGenModel.from_pretrained, lambda p: mc.load_config(type(micro()), p)):
        with pytest.raises(ValueError, match=rf"config\.json: {field}: ") as err:
            load(tmp_path)
        assert "\n" not in str(err.value)


def test_whole_numbers_for_float_fields_still_load(tmp_path, micro):
    model = CoGenModel(micro())
    model.save_pretrained(tmp_path)
    _edit_config(tmp_path, lambda b: b["config"]["flow"].update(shift=1))  # 1, not 1.0
    loaded = CoGenModel.from_pretrained(tmp_path)
    assert loaded.config.flow.shift == 1.0 and isinstance(loaded.config.flow.shift, float)
    assert loaded.config == model.config


def test_a_copied_checkpoint_keeps_verifying(ckpt, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(ckpt, copy)
    assert mc.verify_checksums(copy) == mc.verify_checksums(ckpt)
