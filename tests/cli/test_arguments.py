"""Options built from config dataclasses: choices from ``Literal``, nested configs, ``X | None``,
booleans, tuples; the help is the docstring; only what the user gives changes the config."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Literal

import pytest

from mirascene.cli.arguments import add_config_arguments, config_from_args
from mirascene.reconstruction.pipeline import ReconstructionConfig


@dataclass(frozen=True)
class Inner:
    radius: float = 0.5
    """How far."""
    mode: Literal["fast", "exact"] = "exact"
    """Which way."""


@dataclass(frozen=True)
class Outer:
    steps: int = 3
    """How many."""
    limit: int | None = None
    """An optional cap."""
    flip: bool = False
    """Whether to flip."""
    sizes: tuple[int, ...] = (1, 2)
    """Several sizes."""
    inner: Inner = field(default_factory=Inner)
    """The nested part."""


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_config_arguments(p, Outer, "outer")
    return p


def test_nothing_given_returns_the_base_unchanged():
    base = Outer(steps=9)
    assert config_from_args(base, _parser().parse_args([])) is base


def test_every_kind_of_field_is_parsed_into_the_config():
    args = _parser().parse_args(
        "--steps 4 --limit 7 --flip --sizes 5 6 7 --inner-radius 0.25 --inner-mode fast".split()
    )
    cfg = config_from_args(Outer(), args)
    assert cfg == Outer(4, 7, True, (5, 6, 7), Inner(0.25, "fast"))


def test_literal_fields_are_choices(capsys):
    with pytest.raises(SystemExit):
        _parser().parse_args(["--inner-mode", "slow"])
    assert "invalid choice: 'slow'" in capsys.readouterr().err


def test_help_is_the_docstring_with_the_dataclass_default():
    text = _parser().format_help()
    assert "Which way. (default: exact)" in text
    assert "The nested part" not in text  # a nested config is a group, not an option
    assert "--inner-radius" in text and "How far. (default: 0.5)" in text


def test_a_nested_change_keeps_the_other_nested_fields():
    base = Outer(inner=Inner(radius=0.1, mode="fast"))
    cfg = config_from_args(base, _parser().parse_args(["--inner-radius", "0.3"]))
    assert cfg.inner == Inner(0.3, "fast") and cfg.steps == base.steps


def test_the_pipeline_config_builds_nested_solver_and_alignment_options():
    p = argparse.ArgumentParser()
    add_config_arguments(p, ReconstructionConfig, "reconstruction")
    args = p.parse_args(["--solver", "joint", "--align-alpha", "0.05"])
    cfg = config_from_args(ReconstructionConfig(), args)
    assert cfg.solver == "joint" and cfg.align.alpha == 0.05
    assert cfg.correspondence == ReconstructionConfig().correspondence


def test_one_device_policy():
    import torch

    from mirascene.cli.arguments import add_device_argument, resolve_device

    p = argparse.ArgumentParser()
    add_device_argument(p)
    assert p.parse_args([]).device == "auto"
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto") == expected and resolve_device("cpu") == "cpu"
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA device"):
            resolve_device("cuda")


@pytest.mark.parametrize("command", ["demo", "reconstruct", "train"])
def test_every_model_command_has_the_one_device_option(command):
    from mirascene.cli.app import build_parser
    from mirascene.cli.arguments import DEVICES

    parser = build_parser([command])
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    device = next(a for a in sub.choices[command]._actions if a.dest == "device")
    assert device.default == "auto" and tuple(device.choices) == tuple(DEVICES)
