"""``mira-scene align-demo``: robust Sim(3) alignment on synthetic correspondences (the
solvers of ``mirascene.geometry.align`` against each other, with paper-like noise)."""

from __future__ import annotations

import argparse
import json

from mirascene.cli.arguments import (
    add_config_arguments,
    config_from_args,
    fraction,
    positive_int,
)
from mirascene.formats.atomic import write_text_atomic
from mirascene.geometry.config import AlignConfig, align_preset


def noise_level(text: str) -> str | float:
    """``--noise``: ``paper`` or a non-negative Gaussian sigma."""
    if text == "paper":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'paper' or a number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError("noise must be non-negative")
    return value


def register(sub) -> None:
    """Add ``align-demo`` to the ``mira-scene`` subparsers ``sub``."""
    demo = sub.add_parser(
        "align-demo",
        help="robust Sim(3) alignment on synthetic correspondences, every solver",
        description="Synthesise objects, random poses and paper-like noisy correspondences "
        "with gross outliers; recover each pose with every solver; print errors and times.",
    )
    demo.add_argument(
        "--preset",
        choices=("paper", "tiny"),
        default="paper",
        help="named configuration (default: paper)",
    )
    demo.add_argument("--trials", type=positive_int, default=20, help="objects (default: 20)")
    demo.add_argument(
        "--points",
        type=positive_int,
        default=3000,
        help="correspondences per object (default: 3000)",
    )
    demo.add_argument(
        "--outliers", type=fraction, default=0.3, help="fraction of gross outliers (default: 0.3)"
    )
    demo.add_argument(
        "--noise",
        type=noise_level,
        default="paper",
        help="'paper' (long-tailed, median 0.046 of the object diagonal) or a "
        "Gaussian sigma in object diagonals (default: paper)",
    )
    demo.add_argument(
        "--objects", type=positive_int, default=6, help="objects per shared-up scene (default: 6)"
    )
    demo.add_argument(
        "--data-seed",
        type=int,
        default=0,
        help="seed of the synthetic objects and poses (default: 0)",
    )
    demo.add_argument("--json", metavar="FILE", help="also write the summary as JSON")
    add_config_arguments(demo, AlignConfig, "alignment")
    demo.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run the demo: print both tables and, with ``--json``, write the summary."""
    from mirascene.demos.alignment import format_table, run_alignment_demo

    cfg = config_from_args(align_preset(args.preset), args)
    noise = "paper-like long-tailed" if args.noise == "paper" else f"Gaussian sigma {args.noise}"
    print(
        f"mira-scene align-demo: robust Sim(3) alignment, {args.trials} objects x {args.points} "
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
                {"args": _json_args(args), **summary},
                indent=2,
                default=str,
            ),
        )
        print(f"\nwrote {args.json}")
    return 0


def _json_args(args: argparse.Namespace) -> dict:
    """The command-line values of ``args`` for the JSON summary: the ``run`` callback that
    ``register`` stores in the namespace is no argument and is left out."""
    return {k: v for k, v in vars(args).items() if not callable(v)}
