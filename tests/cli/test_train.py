"""``mira-scene train``'s ablation switches: each reaches the model config and the checkpoint's
``config.json``, an ``--init`` run passes them on, a resumed run refuses to change them, and the
model built from the CLI's ``--no-joint-attention`` config is decoupled (its geometry output
ignores the layout stream's input)."""

from __future__ import annotations

import argparse
import dataclasses

import pytest
import torch

from mirascene.assets import AssetLibrary
from mirascene.cli import train as command
from mirascene.data.config import data_preset
from mirascene.data.generate import generate
from mirascene.model import CoGenModel, tiny


def _parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    command.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(["train", "--preset", "tiny", *argv])


def _configs(*argv: str):
    return command._configs(_parse("--data", "D", "--out", "O", *argv))


def test_every_switch_reaches_the_model_config():
    _, default = _configs()
    assert default == tiny("ccm")  # nothing given: the preset
    switches = {
        "--no-joint-attention": ("transformer", "joint_attention", False),
        "--no-shared-pe": ("transformer", "shared_pe", False),
        "--position-embedding=rope": ("transformer", "position_embedding", "rope"),
        "--no-ccm-point-map": ("layout", "ccm_point_map", False),
        "--logit-mean=1.0": ("flow", "logit_mean", 1.0),
        "--logit-std=0.5": ("flow", "logit_std", 0.5),
        "--geometry-weight=2": ("flow", "geometry_weight", 2.0),
        "--layout-weight=4": ("flow", "layout_weight", 4.0),
    }
    for flag, (part, name, value) in switches.items():
        assert getattr(getattr(default, part), name) != value, flag  # the switch changes it
        _, cfg = _configs(flag)
        assert getattr(getattr(cfg, part), name) == value, flag
        # and nothing else
        assert dataclasses.replace(cfg, **{part: getattr(default, part)}) == default, flag
        assert dataclasses.replace(
            getattr(cfg, part), **{name: getattr(getattr(default, part), name)}
        ) == getattr(default, part)
    for layout in ("raw", "coord_cube"):
        train_config, cfg = _configs("--layout", layout)
        assert train_config.layout == cfg.layout.kind == layout


def _data(root) -> str:
    cfg = dataclasses.replace(data_preset("tiny"), image_size=64, min_visible_pixels=8)
    generate("objects", root, 3, cfg, AssetLibrary(sources=("procedural",)), seed=0, progress=False)
    return str(root)


def test_switches_are_written_into_the_checkpoint(tmp_path):
    data = _data(tmp_path / "data")
    common = ["--data", data, "--batch-size", "2", "--quiet", "--steps", "1"]
    common += ["--val-samples", "1", "--val-sampling-steps", "1"]

    def run(*argv):
        args = _parse(*common, *argv)
        return args.run(args)

    assert run("--stage", "vae", "--out", str(tmp_path / "vae")) == 0
    pre = tmp_path / "pre"
    flags = ["--no-joint-attention", "--position-embedding", "rope", "--layout", "raw"]
    assert (
        run("--stage", "pretrain", "--out", str(pre), "--vae", str(tmp_path / "vae"), *flags) == 0
    )
    cfg = CoGenModel.from_pretrained(pre).config
    assert (cfg.transformer.joint_attention, cfg.transformer.position_embedding) == (False, "rope")
    assert cfg.layout.kind == "raw" and cfg.transformer.shared_pe  # not given: the preset's
    # a fine-tune from it keeps them without being told
    ft = tmp_path / "ft"
    assert run("--stage", "finetune", "--out", str(ft), "--init", str(pre), "--layout", "raw") == 0
    assert CoGenModel.from_pretrained(ft).config.transformer == cfg.transformer
    # a resumed run keeps its config: a switch that differs is refused, the same one is fine
    with pytest.raises(ValueError, match="--joint-attention"):
        run("--out", str(ft), "--resume", "--joint-attention")
    assert command._configs(_parse(*common, "--out", str(ft), "--resume", "--no-joint-attention"))


def _perturb(model, seed=0, std=0.05):
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():  # the zero-initialised gates and heads would hide any coupling
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=g) * std)
    return model


@pytest.mark.parametrize("joint", [False, True])
def test_the_cli_config_without_joint_attention_is_decoupled(joint):
    _, cfg = _configs() if joint else _configs("--no-joint-attention")
    assert cfg.transformer.joint_attention is joint
    torch.manual_seed(0)
    model = _perturb(CoGenModel(cfg)).eval()
    g = torch.Generator().manual_seed(1)
    r, h = cfg.layout.ccm_resolution, 64
    batch = {
        "image": torch.rand(1, 3, h, h, generator=g),
        "mask": (torch.rand(1, 1, h, h, generator=g) > 0.5).float(),
        "crop_image": torch.rand(1, 3, r, r, generator=g),
        "crop_mask": (torch.rand(1, 1, r, r, generator=g) > 0.5).float(),
        "crop_pcm": torch.randn(1, 3, r, r, generator=g),
    }
    xg = torch.randn(model.geometry_shape(1), generator=g)
    xl = torch.randn(model.layout_shape(1), generator=g)
    t = torch.full((1,), 0.4)
    with torch.no_grad():
        cond = model.encode_conditions(batch)
        base = model(xg, xl, t, cond)
        moved = model(xg, torch.randn(xl.shape, generator=g), t, cond)  # only the layout input
    assert not torch.allclose(moved.layout, base.layout, atol=1e-4)
    if joint:  # the contrast: with joint attention the geometry sees the layout stream
        assert not torch.allclose(moved.geometry, base.geometry, atol=1e-4)
    else:
        assert torch.equal(moved.geometry, base.geometry)
