"""``mira-scene demo``: the embedded end-to-end demo.

    mira-scene demo [--out DIR] [--seed N] [--steps N] [--checkpoint DIR] [--no-oracle]
                    [--masks gt|auto]

Renders a seeded scene from asset families the checkpoint never saw, reconstructs it with the
model (and in oracle mode), evaluates both with the paper's protocol and prints the metrics and
the files written (see :mod:`mirascene.demos.scene`).
"""

from __future__ import annotations

import argparse

from mirascene.cli.arguments import (
    add_device_argument,
    check_sampling_arguments,
    positive_int,
    resolve_device,
)

ROWS = {
    "model": "model ({checkpoint})",
    "oracle": "oracle CCM + occupancy",
}


def register(sub) -> None:
    p = sub.add_parser(
        "demo",
        help="render a scene of unseen objects, reconstruct it, evaluate it (the main job)",
        description="Render a seeded scene from asset families the checkpoint never saw, "
        "reconstruct it from its image, masks and depth with the model (and with ground-truth "
        "CCMs and occupancies, the ceiling of every later stage), evaluate both with the "
        "paper's metrics and print them with the paths of the files.",
    )
    p.add_argument("--out", default="mira-scene-demo", metavar="DIR", help="(default: %(default)s)")
    p.add_argument(
        "--seed", type=int, default=0, help="scene and sampling seed, 0 to 2**63-1 (default: 0)"
    )
    p.add_argument(
        "--steps", type=int, help="sampling steps, 1 to 1000 (default: the checkpoint's)"
    )
    p.add_argument(
        "--checkpoint", metavar="DIR", help="a ccm checkpoint (default: the shipped one)"
    )
    p.add_argument("--no-oracle", action="store_true", help="skip the oracle reconstruction")
    p.add_argument(
        "--masks",
        choices=("gt", "auto"),
        default="gt",
        help="masks of the model run: the case's, or segmented from depth (auto; masks.png shows "
        "them beside the ground truth's) (default: gt)",
    )
    add_device_argument(p)
    p.add_argument(
        "--samples", type=positive_int, default=20480, help="evaluation surface samples per object"
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    check_sampling_arguments(args)  # before any import or file: nothing is written
    from mirascene.cli.evaluate import COLUMNS, LABELS, format_metric
    from mirascene.demos.scene import run_demo
    from mirascene.evaluate.protocol import EvaluationConfig

    evaluation = EvaluationConfig(samples=args.samples, emd_samples=min(1024, args.samples))
    print(f"mira-scene demo: seed {args.seed}, output in {args.out}")
    demo = run_demo(
        args.out,
        seed=args.seed,
        checkpoint=args.checkpoint,
        steps=args.steps,
        oracle=not args.no_oracle,
        evaluation=evaluation,
        device=resolve_device(args.device),
        masks=args.masks,
    )
    n = demo.scene_objects
    print(f"scene: {n} objects of the held-out families {', '.join(demo.families)}")
    print(f"case:  {demo.case} (input/, depth/, gt/)\n")
    labels = [LABELS[c].format(tau="0.1") for c in COLUMNS]
    print("| Run | Placed | " + " | ".join(labels) + " |")
    print("| --- | ---: | " + " | ".join("---:" for _ in COLUMNS) + " |")
    checkpoint = args.checkpoint or "shipped tiny-ccm"
    for r in demo.runs:
        name = ROWS[r.name].format(checkpoint=checkpoint)
        if r.name == "model" and args.masks == "auto":
            name += ", auto masks"
        if r.result.error is not None:
            print(f"| {name} | 0/{r.objects} | " + " | ".join("-" for _ in COLUMNS) + " |")
            continue
        means = r.result.means()
        cells = " | ".join(format_metric(c, means[c]) for c in COLUMNS)
        placed = f"{r.reconstructed}/{r.objects}"
        if r.name == "model" and args.masks == "auto":  # GT objects placed, matched by masks
            placed = f"{r.result.placed}/{n}"
        print(f"| {name} | {placed} | {cells} |")
    print(
        "\nMetrics are over every object of the scene, an object not placed at the worst-case "
        "values; CD, EMD, ADD-S in normalised units, ICP-Rot in degrees (docs/metrics.md)."
    )
    if demo.masks_picture is not None:
        fp = demo.runs[0].result.false_positives
        print(
            f"auto masks: {demo.masks_picture} (image | ground truth | auto); {fp} false positives"
        )
    for r in demo.runs:
        print(f"\n{r.name} ({r.seconds:.1f} s): {r.out}/")
        for f in (
            "scene.glb",
            "poses.json",
            "overlay.png",
            "novel.png",
            "report.json",
            "report.html",
        ):
            print(f"  {r.out / f}")
    print(f"\ndone in {demo.seconds:.1f} s")
    return 0
