"""The ``mira-scene`` command.

Subcommands are built from the config dataclasses: every field becomes an option whose help is
the field's docstring (see :func:`mirascene.config.field_docs`).

    mira-scene demo            the embedded end-to-end demo (render, reconstruct, evaluate)
    mira-scene align-demo      robust Sim(3) alignment on synthetic correspondences
    mira-scene correspond      3D-2D correspondence quality (the paper's CUPID comparison)
    mira-scene data objects    object-level training views       (mirascene.cli.data)
    mira-scene data scenes     scene-level views and case folders
    mira-scene data preview    a contact sheet of a data directory
    mira-scene evaluate        the paper's metrics of predicted scenes against case folders
    mira-scene export          a reconstruction as MuJoCo MJCF / pybullet URDF files
    mira-scene reconstruct     image + masks + depth -> posed scene
    mira-scene train           the VAE, pre-training and fine-tuning (torchrun for several)
    mira-scene view            an interactive 3D viewer of a reconstruction or a case (viser)

Each command lives in ``mirascene.cli.<name>`` with ``register(subparsers)`` and ``run``.
Registration is lazy: :func:`main` imports and registers only the command it is given (the
others are listed with the one-line help of :data:`COMMANDS`), so ``mira-scene --help`` and the
light commands never import torch.

Global options, before the command: ``-v`` / ``-vv`` (info / debug messages on stderr) and
``-q`` (errors only, no progress bars); progress bars are drawn only when stderr is a
terminal (:mod:`mirascene.vis.progress`): off a terminal, a command's ``--quiet`` (its
"no progress bar") is set for it.

An ``ImportError``, ``RuntimeError``, ``ValueError`` or ``OSError`` escaping a command ends
with one line on stderr and exit status 1, Ctrl-C with ``mira-scene: interrupted`` and 130;
``MIRASCENE_TRACEBACK=1`` lets them through with their traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Iterable, Sequence

from mirascene import __version__
from mirascene.cli.arguments import (  # noqa: F401  (public names, kept importable here)
    add_config_arguments,
    config_from_args,
    fraction,
    positive_float,
    positive_int,
    shard_arg,
)
from mirascene.vis.progress import configure_logging, progress_enabled

COMMANDS: dict[str, tuple[str, str]] = {
    "demo": (
        "mirascene.cli.demo",
        "render a scene of unseen objects, reconstruct it, evaluate it (the main job)",
    ),
    "align-demo": (
        "mirascene.cli.align_demo",
        "robust Sim(3) alignment on synthetic correspondences, every solver",
    ),
    "correspond": (
        "mirascene.cli.correspond",
        "3D-2D correspondence of reconstructions (Mesh+GT, CCM+GT, CCM+Mesh; CD, FS, 2D-IoU)",
    ),
    "data": (
        "mirascene.cli.data",
        "synthetic data engine: object views, scenes, case folders, previews",
    ),
    "evaluate": (
        "mirascene.cli.evaluate",
        "paper metrics (CD, FS, EMD, 3D-IoU, ICP-Rot, 2D-IoU, ADD-S) of predicted scenes",
    ),
    "export": (
        "mirascene.cli.export",
        "a reconstruction as a MuJoCo MJCF or pybullet URDF scene (floor, convex parts)",
    ),
    "reconstruct": (
        "mirascene.cli.reconstruct",
        "reconstruct a posed compositional scene from an image, masks and depth",
    ),
    "train": (
        "mirascene.cli.train",
        "train the VAE or the co-generation model (pretrain / finetune)",
    ),
    "view": (
        "mirascene.cli.view",
        "interactive 3D viewer of a reconstruction folder or a case folder (viser)",
    ),
}
"""Command name -> (module with ``register`` and ``run``, the one-line help of the listing)."""

TRACEBACK_ENV = "MIRASCENE_TRACEBACK"
"""Set to ``1`` to see the traceback of an error instead of its one-line message."""


def build_parser(commands: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The ``mira-scene`` parser with ``commands`` (default: all) registered in full; the
    other commands are listed with their one-line help only, without importing them."""
    full = set(COMMANDS if commands is None else commands)
    parser = argparse.ArgumentParser(
        prog="mira-scene",
        description="Single-image compositional 3D scene reconstruction through pixel-aligned "
        "Canonical Coordinate Maps (Mira-Scene).",
    )
    parser.add_argument("--version", action="version", version=f"mirascene {__version__}")
    parser.add_argument(
        "-v",
        "--verbose",
        dest="log_verbose",
        action="count",
        default=0,
        help="more messages on stderr (-v: info, -vv: debug); give it before the command",
    )
    parser.add_argument(
        "-q",
        "--quiet",
        dest="log_quiet",
        action="count",
        default=0,
        help="errors only, no progress bars; give it before the command",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in COMMANDS.items():
        if name in full:
            importlib.import_module(module).register(sub)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The command ``argv`` names: its first word that is not an option (the top-level options
    take no value)."""
    return next((a for a in argv if not a.startswith("-")), None)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``mira-scene`` with ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    name = _command_of(argv)
    label = f"mira-scene {name}" if name in COMMANDS else "mira-scene"
    try:
        parser = build_parser([name] if name in COMMANDS else [])
        args = parser.parse_args(argv)
        configure_logging(args.log_verbose - args.log_quiet)
        if getattr(args, "quiet", None) is False and not progress_enabled():
            args.quiet = True  # a command's bars only on a terminal, and not under -q
        if args.command is None:
            parser.print_help()
            return 0
        return args.run(args)
    except KeyboardInterrupt:
        if _traceback_wanted():
            raise
        print("mira-scene: interrupted", file=sys.stderr)
        return 130
    except (ImportError, RuntimeError, ValueError, OSError) as err:
        if _traceback_wanted():
            raise
        print(f"{label}: error: {_one_line(err)}", file=sys.stderr)
        return 1


def _traceback_wanted() -> bool:
    return os.environ.get(TRACEBACK_ENV, "") not in ("", "0")


def _one_line(err: BaseException) -> str:
    """The message of ``err`` on one line: the project's own ``ValueError`` / ``OSError``
    messages as they are, otherwise the exception's name and the first line of its message."""
    text = str(err)
    if isinstance(err, (ValueError, OSError)) and text and "\n" not in text:
        return text
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    text = f"{type(err).__name__}: {lines[0]}" if lines else type(err).__name__
    if isinstance(err, ImportError):
        text += " (an optional dependency of this command may be missing)"
    return f"{text} ({TRACEBACK_ENV}=1 shows the traceback)"
