"""The ``mira-scene`` command.

Subcommands are built from the config dataclasses: every field becomes an option whose help is
the field's docstring (see :func:`mirascene.config.field_docs`).

    mira-scene demo [--trials N] [--points N] [--outliers F] [--noise paper|SIGMA] [--json FILE]
                    [--data-seed N] [alignment options: --alpha, --max-iterations, ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import typing
from collections.abc import Sequence

from mirascene import __version__
from mirascene.config import AlignConfig, align_preset, field_docs
from mirascene.io import write_text_atomic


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


def _noise(text: str) -> str | float:
    if text == "paper":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'paper' or a number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError("noise must be non-negative")
    return value


def _fraction(text: str) -> float:
    value = float(text)
    if not 0.0 <= value < 1.0:
        raise argparse.ArgumentTypeError(f"expected a fraction in [0, 1), got {text}")
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mira-scene",
        description="Single-image compositional 3D scene reconstruction through pixel-aligned "
        "Canonical Coordinate Maps (Mira-Scene).",
    )
    parser.add_argument("--version", action="version", version=f"mirascene {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo = sub.add_parser(
        "demo",
        help="run the embedded demo (now: robust Sim(3) alignment on synthetic correspondences)",
        description="Synthesise objects, random poses and paper-like noisy correspondences "
        "with gross outliers; recover each pose with every solver; print errors and times.",
    )
    demo.add_argument(
        "--preset",
        choices=("paper", "tiny"),
        default="paper",
        help="named configuration (default: paper)",
    )
    demo.add_argument("--trials", type=_positive_int, default=20, help="objects (default: 20)")
    demo.add_argument(
        "--points",
        type=_positive_int,
        default=3000,
        help="correspondences per object (default: 3000)",
    )
    demo.add_argument(
        "--outliers", type=_fraction, default=0.3, help="fraction of gross outliers (default: 0.3)"
    )
    demo.add_argument(
        "--noise",
        type=_noise,
        default="paper",
        help="'paper' (long-tailed, median 0.046 of the object diagonal) or a "
        "Gaussian sigma in object diagonals (default: paper)",
    )
    demo.add_argument(
        "--objects", type=_positive_int, default=6, help="objects per shared-up scene (default: 6)"
    )
    demo.add_argument(
        "--data-seed",
        type=int,
        default=0,
        help="seed of the synthetic objects and poses (default: 0)",
    )
    demo.add_argument("--json", metavar="FILE", help="also write the summary as JSON")
    add_config_arguments(demo, AlignConfig, "alignment")
    return parser


def _run_demo(args: argparse.Namespace) -> int:
    from mirascene.demo import format_table, run_alignment_demo

    cfg = config_from_args(align_preset(args.preset), args)
    noise = "paper-like long-tailed" if args.noise == "paper" else f"Gaussian sigma {args.noise}"
    print(
        f"mira-scene demo: robust Sim(3) alignment, {args.trials} objects x {args.points} "
        f"correspondences, {noise} noise, {args.outliers:.0%} gross outliers, seed {args.data_seed}"
    )
    summary = run_alignment_demo(
        args.trials, args.points, args.outliers, args.noise, args.objects, args.data_seed, cfg
    )
    print("\nSingle objects (medians; box 3D-IoU is the mean):\n")
    print(format_table(summary["single_object"]))
    print(
        f"\nScenes of {args.objects} objects sharing one up direction "
        f"({max(args.points // 10, 50)} correspondences each):\n"
    )
    print(format_table(summary["shared_up"]))
    if args.json:
        write_text_atomic(
            args.json,
            json.dumps(
                {"args": {k: v for k, v in vars(args).items() if k != "func"}, **summary},
                indent=2,
                default=str,
            ),
        )
        print(f"\nwrote {args.json}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return _run_demo(args)  # the only command so far; argparse rejects unknown ones
    except (ValueError, OSError) as err:
        print(f"mira-scene {args.command}: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
