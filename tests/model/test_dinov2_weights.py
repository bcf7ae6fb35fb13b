"""Pretrained DINOv2 weights from a local ``transformers`` folder: copied exactly into a model
built from its config, checked against the folder's sizes, and carried by the model's own
checkpoint (so inference needs no folder). The reference is ``transformers`` itself:
``Dinov2Model.from_pretrained(folder)`` and the raw ``model.safetensors``."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from transformers import Dinov2Config, Dinov2Model

from mirascene.model import CoGenModel, EncoderConfig
from mirascene.model.encoders import (
    Dinov2Encoder,
    load_dinov2_weights,
    use_dinov2_weights,
)

SMALL = {
    "hidden_size": 32,
    "num_hidden_layers": 2,
    "num_attention_heads": 2,
    "patch_size": 14,
    "image_size": 28,
}
"""A ViT small enough for tests: 2 x 32 x 2, patch 14 at 28 px (4 patch tokens)."""

ENCODER = EncoderConfig(
    kind="dinov2", image_size=28, patch_size=14, hidden_size=32, layers=2, heads=2
)
"""The :class:`EncoderConfig` that :data:`SMALL` fits."""


LABELS = (
    "hidden_size",
    "layers (num_hidden_layers)",
    "heads (num_attention_heads)",
    "patch_size",
    "image_size",
    "mlp_ratio",
    "use_swiglu_ffn",
    "hidden_act",
    "layer_norm_eps",
    "qkv_bias",
)
"""How a mismatch error names each checked field."""


def save_dinov2(folder, seed: int = 7, **changes) -> Dinov2Model:
    """Save a randomly initialised ``Dinov2Model`` (``SMALL`` with ``changes``) to ``folder``
    the way a downloaded snapshot looks (``save_pretrained``: config.json + model.safetensors),
    with the LayerScale and mask token perturbed away from their constant initial values."""
    torch.manual_seed(seed)
    model = Dinov2Model(Dinov2Config(**{**SMALL, **changes})).eval()
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.1 * torch.randn_like(p))
    model.save_pretrained(folder)
    return model


def _reference_tokens(folder, images: torch.Tensor, encoder: Dinov2Encoder) -> torch.Tensor:
    """Last-layer patch tokens of ``transformers``' own load of ``folder``, prepared as the
    encoder's docstring states: resize, ImageNet normalisation, drop CLS, plain LayerNorm."""
    reference = Dinov2Model.from_pretrained(folder, local_files_only=True).eval()
    size = ENCODER.image_size
    x = F.interpolate(images, size=(size, size), mode="bilinear", antialias=True)
    x = (x - encoder.mean) / encoder.std
    with torch.no_grad():
        hidden = reference(pixel_values=x, output_hidden_states=True).hidden_states[-1][:, 1:]
    return F.layer_norm(hidden, hidden.shape[-1:])


FILE_NAMES = {
    "attention.attention.query.": "attention.q_proj.",
    "attention.attention.key.": "attention.k_proj.",
    "attention.attention.value.": "attention.v_proj.",
    "attention.output.dense.": "attention.o_proj.",
}
"""The released (file) names of the attention weights and the module names of ``transformers``
5 (which renames them on load); other names are the same in both."""


def _in_memory_name(name: str, state: dict) -> str:
    if name in state:
        return name
    for old, new in FILE_NAMES.items():
        name = name.replace(old, new)
    return name


def _assert_holds_folder(encoder: Dinov2Encoder, folder) -> None:
    """Every tensor of ``folder/model.safetensors`` (read raw) is in the encoder, bit for bit."""
    saved = load_file(folder / "model.safetensors")
    state = encoder.model.state_dict()
    assert {_in_memory_name(k, state) for k in saved} == set(state)
    for k, v in saved.items():
        assert torch.equal(state[_in_memory_name(k, state)], v), k


def test_weights_are_copied_into_a_model_built_from_its_config(tmp_path, micro, batch):
    folder = tmp_path / "dinov2"
    save_dinov2(folder)
    torch.manual_seed(0)
    model = CoGenModel(dataclasses.replace(micro(), encoder=ENCODER))
    before = {k: v.clone() for k, v in model.state_dict().items()}
    saved = load_file(folder / "model.safetensors")
    assert not torch.equal(model.encoder.model.embeddings.cls_token, saved["embeddings.cls_token"])

    encoder = load_dinov2_weights(model, folder)
    assert encoder is model.encoder
    _assert_holds_folder(encoder, folder)
    # only the encoder changed, and it stays frozen
    for k, v in model.state_dict().items():
        if not k.startswith("encoder."):
            assert torch.equal(v, before[k]), k
    assert not any(p.requires_grad for p in model.encoder.parameters())

    images = torch.rand(2, 3, 40, 40, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        tokens = model.encoder.eval()(images)
    assert tokens.shape == (2, ENCODER.tokens_per_image, 32)
    torch.testing.assert_close(tokens, _reference_tokens(folder, images, encoder))
    with torch.no_grad():
        assert model.encode_conditions(batch(model.config, 1)).geometry.shape == (1, 16, 32)


def test_the_model_checkpoint_carries_the_weights_to_inference(tmp_path, micro):
    folder = tmp_path / "dinov2"
    save_dinov2(folder)
    cfg = dataclasses.replace(micro(), encoder=ENCODER)
    with use_dinov2_weights(folder):
        model = CoGenModel(cfg)
    _assert_holds_folder(model.encoder, folder)
    assert not torch.equal(  # outside the context a build is random again
        CoGenModel(cfg).encoder.model.embeddings.cls_token, model.encoder.model.embeddings.cls_token
    )
    model.save_pretrained(tmp_path / "model")
    loaded = CoGenModel.from_pretrained(tmp_path / "model")
    _assert_holds_folder(loaded.encoder, folder)
    images = torch.rand(1, 3, 28, 28, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        tokens = loaded.encoder.eval()(images)
    torch.testing.assert_close(tokens, _reference_tokens(folder, images, loaded.encoder))


def test_from_pretrained_with_a_matching_config(tmp_path):
    folder = tmp_path / "dinov2"
    save_dinov2(folder)
    encoder = Dinov2Encoder.from_pretrained(folder, ENCODER)
    assert encoder.config == ENCODER
    _assert_holds_folder(encoder, folder)
    with pytest.raises(ValueError, match="layers"):
        Dinov2Encoder.from_pretrained(folder, dataclasses.replace(ENCODER, layers=3))


@pytest.mark.parametrize(
    "changes, fields",
    [
        ({"hidden_size": 64}, ["hidden_size"]),
        ({"num_hidden_layers": 3}, ["layers (num_hidden_layers)"]),
        ({"num_attention_heads": 4}, ["heads (num_attention_heads)"]),
        ({"patch_size": 7}, ["patch_size"]),
        ({"image_size": 42}, ["image_size"]),
        ({"use_swiglu_ffn": True}, ["use_swiglu_ffn"]),
        (
            {"hidden_size": 64, "num_hidden_layers": 1},
            ["hidden_size", "layers (num_hidden_layers)"],
        ),
    ],
)
def test_a_folder_of_another_size_names_the_fields(tmp_path, changes, fields):
    folder = tmp_path / "other"
    save_dinov2(folder, **changes)
    encoder = Dinov2Encoder(ENCODER)
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    with pytest.raises(ValueError, match="do not fit the encoder") as err:
        load_dinov2_weights(encoder, folder)
    message = str(err.value)
    assert str(folder) in message and "\n" not in message
    for label in LABELS:  # exactly the mismatched fields, with both values
        assert (f"{label}: folder" in message) == (label in fields), label
    for k, v in encoder.state_dict().items():  # nothing was half-loaded
        assert torch.equal(v, before[k]), k


def test_missing_or_foreign_folders_are_named(tmp_path, micro):
    encoder = Dinov2Encoder(ENCODER)
    missing = tmp_path / "facebook" / "dinov2-large"
    with pytest.raises(ValueError, match=f"{missing} does not exist"):
        load_dinov2_weights(encoder, missing)
    with pytest.raises(ValueError, match="does not exist"):
        Dinov2Encoder.from_pretrained(missing)

    folder = tmp_path / "dinov2"
    save_dinov2(folder)
    (folder / "model.safetensors").unlink()
    with pytest.raises(ValueError, match=f"{folder} has no model.safetensors"):
        load_dinov2_weights(encoder, folder)

    ours = tmp_path / "cogen"  # also config.json + model.safetensors, but not a DINOv2
    CoGenModel(micro()).save_pretrained(ours)
    assert "model_type" not in json.loads((ours / "config.json").read_text())
    with pytest.raises(ValueError, match="not a 'dinov2' one"):
        load_dinov2_weights(encoder, ours)

    save_dinov2(tmp_path / "good")
    with pytest.raises(ValueError, match="need a Dinov2Encoder; the model has ConvEncoder"):
        load_dinov2_weights(CoGenModel(micro()), tmp_path / "good")


def test_a_folder_lacking_weights_is_named_but_the_mask_token_is_optional(tmp_path):
    folder = tmp_path / "dinov2"
    save_dinov2(folder)
    saved = load_file(folder / "model.safetensors")
    del saved["embeddings.mask_token"]  # unused by the encoder: loading keeps its own
    save_file(saved, folder / "model.safetensors", metadata={"format": "pt"})
    encoder = Dinov2Encoder(ENCODER)
    mask_token = encoder.model.embeddings.mask_token.clone()
    load_dinov2_weights(encoder, folder)
    assert torch.equal(encoder.model.embeddings.mask_token, mask_token)
    assert torch.equal(encoder.model.layernorm.weight, saved["layernorm.weight"])

    del saved["layernorm.weight"]
    save_file(saved, folder / "model.safetensors", metadata={"format": "pt"})
    with pytest.raises(ValueError, match=f"{folder} lack or mis-shape layernorm.weight"):
        load_dinov2_weights(Dinov2Encoder(ENCODER), folder)


def test_half_precision_weights_load_into_the_float32_encoder(tmp_path):
    folder = tmp_path / "dinov2"
    save_dinov2(folder)
    Dinov2Model.from_pretrained(folder).to(torch.bfloat16).save_pretrained(folder)
    saved = load_file(folder / "model.safetensors")
    assert saved["layernorm.weight"].dtype == torch.bfloat16
    encoder = Dinov2Encoder(ENCODER)
    load_dinov2_weights(encoder, folder)
    assert encoder.model.layernorm.weight.dtype == torch.float32
    assert torch.equal(encoder.model.layernorm.weight, saved["layernorm.weight"].float())
    cls_token = Dinov2Encoder.from_pretrained(folder).model.embeddings.cls_token
    assert cls_token.dtype == torch.float32
    assert torch.equal(cls_token, saved["embeddings.cls_token"].float())
