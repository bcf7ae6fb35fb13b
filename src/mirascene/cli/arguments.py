"""Argument helpers shared by the subcommands: options built from config dataclasses (every
field an option, its docstring the help; :func:`mirascene.config.field_docs`) and argument
types. They live here, below the commands, so that no command imports :mod:`mirascene.cli`,
which imports every command."""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing

from mirascene.config import field_docs


def add_config_arguments(
    parser: argparse.ArgumentParser, cls: type, title: str, prefix: str = ""
) -> None:
    """One ``--field-name`` option per field of dataclass ``cls``; defaults stay ``None`` so
    that only what the user gives overrides the preset.

    A ``Literal`` field becomes a choice, a ``bool`` a ``--x / --no-x`` pair, a ``tuple`` a
    list of values, ``X | None`` an ``X`` option, and a field that is itself a config dataclass
    its own group of options named ``--field-subfield`` (``prefix`` carries the outer names).
    The help is the field's docstring and its default, read from the dataclass (never
    restated).
    """
    group = parser.add_argument_group(title)
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        hint = _strip_none(hints[f.name])
        name = prefix + f.name
        if dataclasses.is_dataclass(hint):
            add_config_arguments(parser, hint, f"{title}: {f.name}", prefix=name + "__")
            continue
        flag = "--" + name.replace("__", "-").replace("_", "-")
        help_text = f"{docs[f.name]} (default: {_default(f)})".replace("%", "%%")
        common = {"dest": name, "default": None, "help": help_text}
        origin = typing.get_origin(hint)
        if origin is typing.Literal:
            choices = typing.get_args(hint)
            group.add_argument(flag, type=type(choices[0]), choices=choices, **common)
        elif origin is tuple:
            (elem, *_) = typing.get_args(hint)
            group.add_argument(flag, type=elem, nargs="+", metavar=f.name.upper(), **common)
        elif hint is bool:
            group.add_argument(flag, action=argparse.BooleanOptionalAction, **common)
        else:
            group.add_argument(flag, type=hint, metavar=f.name.upper(), **common)


def config_from_args(base, args: argparse.Namespace, prefix: str = ""):
    """``base`` with the fields the user set on the command line replaced (nested config
    fields too, from the options :func:`add_config_arguments` made for them)."""
    changes = {}
    for f in dataclasses.fields(base):
        name = prefix + f.name
        current = getattr(base, f.name)
        if dataclasses.is_dataclass(current) and not isinstance(current, type):
            nested = config_from_args(current, args, prefix=name + "__")
            if nested is not current:
                changes[f.name] = nested
            continue
        value = getattr(args, name, None)
        if value is not None:
            changes[f.name] = tuple(value) if isinstance(value, list) else value
    return dataclasses.replace(base, **changes) if changes else base


def _strip_none(hint):
    """``X | None`` (or ``Optional[X]``) -> ``X``; anything else unchanged."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return rest[0]
    return hint


def _default(f: dataclasses.Field):
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def fraction(text: str) -> float:
    """A number in [0, 1)."""
    value = float(text)
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 1), got {text}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text}")
    return value


def positive_float(text: str) -> float:
    """A number > 0."""
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


DEVICES = ("auto", "cpu", "cuda")
"""The ``--device`` choices of every command that runs a model."""


def add_device_argument(parser: argparse.ArgumentParser) -> None:
    """The one ``--device`` policy: ``auto`` (the default) is CUDA when available, else CPU."""
    parser.add_argument(
        "--device",
        choices=DEVICES,
        default="auto",
        help="where models run: auto (CUDA when available, else CPU), cpu or cuda",
    )


def resolve_device(name: str) -> str:
    """``auto`` -> ``cuda`` or ``cpu`` (as :func:`torch.cuda.is_available` says); ``cuda``
    without a CUDA device is a one-line error, not a late failure inside a model."""
    import torch

    if name not in DEVICES:
        raise ValueError(f"--device {name!r}: choose one of {', '.join(DEVICES)}")
    available = torch.cuda.is_available()
    if name == "cuda" and not available:
        raise ValueError("--device cuda: no CUDA device is available (torch sees none)")
    return ("cuda" if available else "cpu") if name == "auto" else name


def shard_arg(text: str):
    """``--shard i/n`` as a :class:`mirascene.config.Shard`."""
    from mirascene.config import Shard

    try:
        return Shard.parse(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def check_sampling_arguments(args: argparse.Namespace) -> None:
    """``--seed`` in ``[0, 2**63 - 1]`` and ``--steps`` (where the command has it) in
    ``[1, MAX_SAMPLING_STEPS]``, else a one-line ``ValueError``; a command calls it before any
    work, so that nothing is written for a bad value."""
    from mirascene.config import MAX_SAMPLING_STEPS, check_int_range, check_seed

    if getattr(args, "seed", None) is not None:
        check_seed(args.seed, "--seed")
    if getattr(args, "steps", None) is not None:
        check_int_range(args.steps, 1, MAX_SAMPLING_STEPS, "--steps")


__all__ = [
    "DEVICES",
    "add_config_arguments",
    "add_device_argument",
    "check_sampling_arguments",
    "config_from_args",
    "fraction",
    "positive_float",
    "positive_int",
    "resolve_device",
    "shard_arg",
]
