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
import sys
from collections.abc import Sequence

from mirascene import __version__
from mirascene.commands.arguments import (  # noqa: F401  (public names, kept importable here)
    add_config_arguments,
    config_from_args,
    fraction,
    positive_float,
    positive_int,
    shard_arg,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mira-scene",
        description="Single-image compositional 3D scene reconstruction through pixel-aligned "
        "Canonical Coordinate Maps (Mira-Scene).",
    )
    parser.add_argument("--version", action="version", version=f"mirascene {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    from mirascene.commands import (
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
