"""The ``mira-scene`` command.

Subcommands are built from the config dataclasses: every field becomes an option whose help is
the field's docstring (see :func:`mirascene.config.field_docs`).

    mira-scene demo            the embedded end-to-end demo (render, reconstruct, evaluate)
    mira-scene align-demo      robust Sim(3) alignment on synthetic correspondences
    mira-scene data objects    object-level training views       (mirascene.commands.data)
    mira-scene data scenes     scene-level views and case folders
    mira-scene data preview    a contact sheet of a data directory
    mira-scene evaluate        the paper's metrics of predicted scenes against case folders
    mira-scene reconstruct     image + masks + depth -> posed scene
    mira-scene train           the VAE, pre-training and fine-tuning (torchrun for several)

Each command lives in ``mirascene.commands.<name>`` with ``register(subparsers)`` and ``run``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import typing
from collections.abc import Sequence

from mirascene import __version__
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
    value = float(text)
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 1), got {text}")
    return value


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text}")
    return value


def positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


def shard_arg(text: str):
    """``--shard i/n`` as a :class:`mirascene.shard.Shard`."""
    from mirascene.shard import Shard

    try:
        return Shard.parse(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mira-scene",
        description="Single-image compositional 3D scene reconstruction through pixel-aligned "
        "Canonical Coordinate Maps (Mira-Scene).",
    )
    parser.add_argument("--version", action="version", version=f"mirascene {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    from mirascene.commands import (  # they use the helpers above
        align_demo,
        data,
        demo,
        evaluate,
        reconstruct,
        train,
    )

    for command in (demo, align_demo, data, evaluate, reconstruct, train):
        command.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return args.run(args)
    except (ValueError, OSError) as err:
        print(f"mira-scene {args.command}: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
