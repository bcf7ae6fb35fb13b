"""``mira-scene data objects|scenes|preview``: the synthetic data engine from the command line.

mira-scene data objects --out DIR --count N [--preset tiny|paper] [--seed S] [--shard i/n]
mira-scene data scenes  --out DIR --count N [...] [--no-cases]
mira-scene data preview DIR [--out sheet.png] [--count 8]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mirascene.cli.arguments import (
    add_config_arguments,
    check_sampling_arguments,
    config_from_args,
    positive_int,
    shard_arg,
)
from mirascene.config import PRESETS, Shard
from mirascene.data.config import DataConfig, data_preset

SOURCES = ("procedural", "pybullet")  # mirascene.assets.SOURCES, without importing trimesh


def register(sub) -> None:
    data = sub.add_parser(
        "data",
        help="synthetic data engine: object views, scenes, case folders, previews",
        description="Render CCM-supervised training samples from packaged assets.",
    )
    what = data.add_subparsers(dest="data_command", metavar="WHAT", required=True)
    for kind, text in (
        ("objects", "object-level views: one object per view (pre-training)"),
        ("scenes", "scene-level views: 2-8 objects on a ground plane (fine-tuning, benchmark)"),
    ):
        p = what.add_parser(kind, help=text, description=text)
        p.add_argument("--out", required=True, metavar="DIR", help="data directory to write")
        p.add_argument("--count", type=positive_int, required=True, help="views in all shards")
        p.add_argument("--preset", choices=PRESETS, default="paper", help="(default: paper)")
        p.add_argument(
            "--seed", type=int, default=0, help="generation seed, 0 to 2**63-1 (default: 0)"
        )
        p.add_argument(
            "--shard",
            type=shard_arg,
            default=Shard(),
            metavar="i/n",
            help="write views j = i mod n",
        )
        p.add_argument(
            "--sources", nargs="+", choices=SOURCES, default=list(SOURCES), help="asset sources"
        )
        p.add_argument("--families", nargs="+", metavar="F", help="use only these families")
        p.add_argument(
            "--exclude-families", nargs="+", default=[], metavar="F", help="hold these out"
        )
        p.add_argument(
            "--family-weights",
            nargs="+",
            type=family_weight,
            default=[],
            metavar="F=W",
            help="draw family F with relative weight W (the others weigh 1)",
        )
        if kind == "scenes":
            p.add_argument(
                "--no-cases", action="store_true", help="do not write case folders (cases/)"
            )
        p.add_argument("--quiet", action="store_true", help="no progress bar")
        add_config_arguments(p, DataConfig, "data settings (override the preset)")
        p.set_defaults(run=run_generate, kind=kind)
    pv = what.add_parser(
        "preview",
        help="contact sheet PNG of a data directory",
        description="Write a contact sheet: image, masks, depth and CCM as colours.",
    )
    pv.add_argument("dir", metavar="DIR", help="a data directory or a folder of case folders")
    pv.add_argument("--out", metavar="PNG", help="output file (default: DIR/preview.png)")
    pv.add_argument("--count", type=positive_int, default=8, help="views to show (default: 8)")
    pv.set_defaults(run=run_preview)


def family_weight(text: str) -> tuple[str, float]:
    """``F=W`` -> ``(F, W)`` for ``--family-weights``."""
    name, sep, value = text.partition("=")
    try:
        weight = float(value)
    except ValueError:
        weight = float("nan")
    if not sep or not name or not weight >= 0:
        raise argparse.ArgumentTypeError(f"expected FAMILY=WEIGHT with WEIGHT >= 0, got {text!r}")
    return name, weight


def run_generate(args: argparse.Namespace) -> int:
    from mirascene.assets import AssetLibrary
    from mirascene.data.generate import generate

    check_sampling_arguments(args)  # --seed in [0, 2**63 - 1] before anything is written
    cfg = config_from_args(data_preset(args.preset), args)
    library = AssetLibrary(
        sources=tuple(args.sources),
        families=args.families,
        exclude_families=tuple(args.exclude_families),
        family_weights=dict(args.family_weights),
    )
    if library.pybullet_missing:
        print(
            f"warning: no pybullet assets ({library.pybullet_missing}); "
            f"using {len(library.families)} families",
            file=sys.stderr,
        )
    report = generate(
        args.kind,
        args.out,
        args.count,
        cfg,
        library,
        seed=args.seed,
        shard=args.shard,
        preset=args.preset,
        write_cases=not getattr(args, "no_cases", False),
        progress=not args.quiet,
    )
    print(
        f"wrote {report.samples} samples from {report.views} {args.kind} views to {args.out} "
        f"in {report.seconds:.1f} s (index {report.index})"
    )
    return 0


def run_preview(args: argparse.Namespace) -> int:
    from mirascene.data.preview_dir import preview_directory

    out = Path(args.out) if args.out else Path(args.dir) / "preview.png"
    shown = preview_directory(args.dir, out, args.count)
    print(f"wrote {out} ({shown} views)")
    return 0
