"""Argument helpers shared by the subcommands: options built from config dataclasses (every
field an option, its docstring the help; :func:`mirascene.config.field_docs`) and argument
types. They live here, below the commands, so that no command imports :mod:`mirascene.cli`,
which imports every command."""

from __future__ import annotations

import argparse
import dataclasses
import typing

from mirascene.config import field_docs


def add_config_arguments(parser: argparse.ArgumentParser, cls: type, title: str) -> None:
    """One ``--field-name`` option per field of dataclass ``cls``; defaults stay ``None`` so
    that only what the user gives overrides the preset."""
    group = parser.add_argument_group(title)
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        flag = "--" + f.name.replace("_", "-")
        help_text = f"{docs[f.name]} (default: {f.default})".replace("%", "%%")
        if typing.get_origin(hint) is tuple:
            (elem, *_) = typing.get_args(hint)
            group.add_argument(
                flag, type=elem, nargs="+", default=None, help=help_text, metavar=f.name.upper()
            )
        elif hint is bool:
            group.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=None, help=help_text
            )
        else:
            group.add_argument(
                flag, type=hint, default=None, help=help_text, metavar=f.name.upper()
            )


def config_from_args(base, args: argparse.Namespace):
    """``base`` with the fields the user set on the command line replaced."""
    changes = {}
    for f in dataclasses.fields(base):
        value = getattr(args, f.name, None)
        if value is not None:
            changes[f.name] = tuple(value) if isinstance(value, list) else value
    return dataclasses.replace(base, **changes)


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


def shard_arg(text: str):
    """``--shard i/n`` as a :class:`mirascene.config.Shard`."""
    from mirascene.config import Shard

    try:
        return Shard.parse(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


__all__ = [
    "add_config_arguments",
    "config_from_args",
    "fraction",
    "positive_float",
    "positive_int",
    "shard_arg",
]
