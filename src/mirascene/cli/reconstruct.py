"""``mira-scene reconstruct``: image + masks + depth in, a posed compositional scene out.

    mira-scene reconstruct CASE_DIR --out DIR [--oracle] [--solver umeyama|ransac|irls|joint]
    mira-scene reconstruct CASES_DIR --out DIR [--oracle] [--shard i/n]     (one folder per case)
    mira-scene reconstruct --image IMG --masks M0.png M1.png ... --depth D.npy --fov 60 --out DIR
    mira-scene reconstruct --image IMG --masks ... --depth-model moge --depth-weights W --out DIR
    mira-scene reconstruct --image IMG --depth D.npy --fov 60 --masks auto --out DIR
    mira-scene reconstruct CASE_DIR --masks sam --sam-weights SAM_DIR --out DIR

``--masks`` takes mask files, a folder of ``mask_NNN.png``, ``auto`` (segmented from the depth,
no weights) or ``sam`` (SAM from a local folder); with ``auto`` / ``sam`` the ``segment`` stage
runs first and writes ``OUT/masks/`` (:mod:`mirascene.cli.mask_options`).

The CCM and the occupancy come from a trained model, ``--checkpoint DIR`` (default: the shipped
checkpoint, see :mod:`mirascene.reconstruction.predict`); ``--oracle`` reads them off a case's
ground truth
(``gt/scene_camera.glb``) instead, so every other stage runs without a model.

Stage results are kept in ``OUT/stages/`` (:mod:`mirascene.reconstruction.stages`): a rerun into
the same
``--out`` loads what is done and reruns only what changed (one object's stages for one changed
mask); ``--force STAGE ...`` reruns those stages and every stage after them (give it after the
case folder).

Each case's ``--out`` folder is replaced as one set at the end
(:mod:`mirascene.reconstruction.outputs`): files
of an earlier run that this one does not write are gone, the stage cache is kept, and a failed
or interrupted run (an error, Ctrl-C, a kill) leaves the folder as it was. ``poses.json``
records the run id that every other file is checked against (:mod:`mirascene.formats.manifest`).

Exit status: 0 when the scene was written, even if some objects failed (an empty mask, too few
correspondences): those are listed on stderr and carry their status in ``poses.json`` and
``report.json``. 1 for bad input, with a message naming the file; nothing is written then.
A folder of cases reports each bad case on stderr (``CASE: error: ...``; its ``OUT/CASE`` is
left as it was) and goes on with the next; the exit status is 1 at the end if any failed.
``--depth-scale`` applies to a ``--depth`` file of any format; with a case folder (whose depth is
in metres) or ``--depth-model`` it is refused.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from mirascene.cli.arguments import (
    add_config_arguments,
    add_device_argument,
    check_sampling_arguments,
    config_from_args,
    positive_float,
    positive_int,
    resolve_device,
    shard_arg,
)
from mirascene.cli.mask_options import (
    add_mask_arguments,
    build_segmenter,
    check_mask_arguments,
    mask_paths,
    masks_mode,
    segment_into,
    stage_force,
)
from mirascene.config import Shard
from mirascene.reconstruction.config import SOLVERS
from mirascene.reconstruction.stages import STAGES


def register(sub) -> None:
    p = sub.add_parser(
        "reconstruct",
        help="reconstruct a posed compositional scene from an image, masks and depth",
        description="Crop, predict, paste, correspond, align, mesh, assemble and export.",
    )
    p.add_argument("case", nargs="?", metavar="CASE_DIR", help="a case folder, or a folder of them")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--image", metavar="IMG", help="input image (instead of a case folder)")
    add_mask_arguments(p)  # --masks FILES|DIR|auto|sam, --sam-weights (cli/mask_options.py)
    p.add_argument("--depth", metavar="FILE", help="depth map (.npy, or 16-bit .png)")
    p.add_argument(
        "--depth-scale",
        type=positive_float,
        help="metres per depth unit, any format (default: 1 for .npy, 1e-3 for 16-bit PNG mm)",
    )
    p.add_argument(
        "--depth-model",
        choices=("moge", "depth-anything"),
        help="estimate the depth with a monocular model instead of --depth",
    )
    p.add_argument("--depth-weights", metavar="DIR", help="local weights of --depth-model")
    p.add_argument("--fov", type=positive_float, metavar="DEG", help="horizontal field of view")
    p.add_argument("--intrinsics", metavar="FILE", help="3 x 3 intrinsics (.npy or text)")
    p.add_argument("--oracle", action="store_true", help="ground-truth CCM and occupancy")
    p.add_argument("--checkpoint", metavar="DIR", help="a trained model (default: the shipped one)")
    add_device_argument(p)
    p.add_argument(
        "--seed", type=int, default=0, help="sampling seed of the model, 0 to 2**63-1 (default: 0)"
    )
    p.add_argument(
        "--steps", type=int, help="sampling steps, 1 to 1000 (default: the checkpoint's)"
    )
    p.add_argument(
        "--layout-temperature",
        type=float,
        metavar="TAU",
        help="scale of the CCM stream's starting noise, >= 0 (0: deterministic given the "
        "geometry noise; 1: the paper's sampler; default: the checkpoint's)",
    )
    p.add_argument(
        "--solver",
        choices=SOLVERS,
        default="ransac",
        help="pose solver of the CCM pairs: per-object umeyama, ransac (the paper's) or irls, or "
        "joint (shared up, on RANSAC fits); a baseline checkpoint's decoded pose is used as is "
        "(default: ransac)",
    )
    p.add_argument(
        "--ccm-resolution",
        type=positive_int,
        help="crop size R (default: the model's; 296 with --oracle)",
    )
    p.add_argument("--occupancy-resolution", type=positive_int, default=64, help="oracle N")
    p.add_argument(
        "--oracle-mesh",
        choices=("gt", "occupancy"),
        default="gt",
        help="oracle meshes: the GT mesh, or marching cubes of its occupancy (default: gt)",
    )
    p.add_argument(
        "--force",
        nargs="+",
        choices=("segment", *STAGES),
        default=(),
        metavar="STAGE",
        help=f"recompute these stages and all after them (segment, {', '.join(STAGES)})",
    )
    p.add_argument("--shard", type=shard_arg, default=Shard(), metavar="i/n")
    p.add_argument(
        "--no-floor",
        dest="floor",
        action="store_false",
        help="leave the floor node out of scene.glb (poses.json still records the floor)",
    )
    p.add_argument(
        "--no-physics",
        dest="physics",
        action="store_false",
        help="skip stage physics (floor, support, overlaps): every pose as fitted, no floor",
    )
    _add_stage_configs(p)
    p.set_defaults(run=run)


def _add_stage_configs(p: argparse.ArgumentParser) -> None:
    """The nested configs of ``ReconstructionConfig`` as option groups (``--correspondence-*``,
    ``--align-*``, ``--physics-*``), each field's docstring its help; only what is given
    overrides the defaults (:func:`mirascene.cli.arguments.config_from_args`)."""
    from mirascene.geometry.config import AlignConfig, CorrespondenceConfig
    from mirascene.physics.config import PhysicsConfig

    for name, cls in (
        ("correspondence", CorrespondenceConfig),
        ("align", AlignConfig),
        ("physics", PhysicsConfig),
    ):
        add_config_arguments(p, cls, f"stage settings: {name}", prefix=name + "__")


def run(args: argparse.Namespace) -> int:
    _check_arguments(args)
    out = Path(args.out)
    segmenter = build_segmenter(args)  # --masks auto|sam (None: mask files)
    if args.image:
        scene = read_inputs(args)
        report = reconstruct(args, scene, None, out, segmenter=segmenter)
        _summarise(Path(args.image).name, out, report)
        return 0
    from mirascene.depth import load_case_depth
    from mirascene.formats.cases import find_cases, read_case
    from mirascene.reconstruction.pipeline import SceneInput

    root = Path(args.case)
    cases = [root] if (root / "input" / "scene.png").is_file() else find_cases(root)
    if not cases:
        raise ValueError(f"{root}: no case folders (input/scene.png) found")
    model = None if args.oracle else build_predictor(args, None, None)  # one for all cases
    failed, mine = [], list(args.shard.items(len(cases)))
    from mirascene.vis.progress import progress

    for j in progress(mine, desc="cases", unit="case", quiet=len(mine) < 2):
        case_dir = cases[j]
        dest = out if len(cases) == 1 else out / case_dir.name
        try:
            if segmenter is not None:  # the case's image and depth; its masks are not read
                case, scene = None, _unmasked(case_dir / "input" / "scene.png", case_dir)
            else:
                case = read_case(case_dir, gt=args.oracle)  # ground truth only for --oracle
                scene = SceneInput(case.image, case.masks, load_case_depth(case_dir))
            report = reconstruct(args, scene, case, dest, model, segmenter)
        except (ValueError, OSError) as err:  # this case is bad: say so, go on to the next
            if len(cases) == 1 or os.environ.get("MIRASCENE_TRACEBACK", "") not in ("", "0"):
                raise
            print(f"{case_dir.name}: error: {' '.join(str(err).split())}", file=sys.stderr)
            failed.append(case_dir.name)
            continue
        _summarise(case_dir.name, dest, report)
    if failed:
        names = ", ".join(failed[:5]) + (", ..." if len(failed) > 5 else "")
        print(
            f"mira-scene reconstruct: {len(failed)} of {len(mine)} cases failed ({names})",
            file=sys.stderr,
        )
        return 1
    return 0


def reconstruct(args, scene, case, dest: Path, predictor=None, segmenter=None) -> dict:
    """Reconstruct ``scene`` into ``dest`` (stage cache ``dest/stages``) as one set: in a fresh
    folder beside it that replaces it at the end (:mod:`mirascene.formats.transaction`), so that a
    failed or interrupted run leaves ``dest`` as it was, cache included; returns the report.
    With a ``segmenter`` the masks of ``scene`` are segmented first (``dest/masks``)."""
    from mirascene.formats.transaction import replacing
    from mirascene.reconstruction.config import config_for_predictor
    from mirascene.reconstruction.outputs import write_outputs
    from mirascene.reconstruction.pipeline import Reconstructor

    if predictor is None:
        predictor = build_predictor(args, scene, case)
    given = {"ccm_resolution": args.ccm_resolution} if args.ccm_resolution else {}
    base = config_for_predictor(predictor, solver=args.solver, **given)
    config = config_from_args(base, args)  # --align-alpha etc. over the predictor's
    if not getattr(args, "physics", True):
        config = replace(config, physics=replace(config.physics, enabled=False))
    with replacing(dest) as tmp:
        if segmenter is not None:
            scene, seg = segment_into(args, segmenter, scene, tmp)
        force = stage_force(args)
        rec = Reconstructor(predictor, config, cache_dir=tmp / "stages", force=force)(scene)
        if segmenter is not None:  # the segment stage in report.json, before crop
            rec = replace(rec, stages={"segment": seg.report(), **rec.stages})
            rec = replace(rec, timings={"segment": seg.seconds, **rec.timings})
        return write_outputs(tmp, scene, rec, floor=getattr(args, "floor", True))


def build_predictor(args: argparse.Namespace, scene, case):
    """The ``predict`` stage: the oracle of ``case``'s ground truth (``--oracle``), else the
    trained model of ``--checkpoint`` (None: the shipped one)."""
    if args.oracle:
        from mirascene.reconstruction.pipeline import OraclePredictor

        if case is None or case.objects is None:
            raise ValueError("--oracle needs a case folder with ground truth (gt/scene_camera.glb)")
        return OraclePredictor(
            [o.mesh for o in case.objects],
            [o.pose for o in case.objects],
            scene.depth,
            occupancy_resolution=args.occupancy_resolution,
            exact_mesh=args.oracle_mesh == "gt",
        )
    from mirascene.reconstruction.predict import load_predictor

    device = resolve_device(args.device)
    return load_predictor(
        args.checkpoint,
        seed=args.seed,
        steps=args.steps,
        layout_temperature=args.layout_temperature,
        device=device,
    )


def read_inputs(args: argparse.Namespace):
    """The ``SceneInput`` of ``--image``, ``--masks`` and ``--depth`` / ``--depth-model``."""
    from mirascene.formats.images import read_image, read_masks
    from mirascene.reconstruction.pipeline import SceneInput

    image = read_image(args.image)
    if masks_mode(args) in ("auto", "sam"):  # segmented later, inside the output transaction
        masks = np.zeros((0, *image.shape[:2]), bool)
    else:
        masks = read_masks(mask_paths(args), image.shape[:2])
    if args.depth_model:
        from mirascene.depth.monocular import estimate_depth

        depth = estimate_depth(
            args.depth_model,
            args.depth_weights,
            image,
            fov_deg=args.fov,
            intrinsics=args.intrinsics,
        )
    else:
        from mirascene.depth import load_depth

        depth = load_depth(
            args.depth,
            fov_deg=args.fov,
            intrinsics=args.intrinsics,
            scale=args.depth_scale,
            size=image.shape[:2],
        )
    return SceneInput(image, masks, depth)


def _unmasked(image_path: Path, case_dir: Path):
    """A case's image and depth as a ``SceneInput`` without masks (to be segmented)."""
    from mirascene.depth import load_case_depth
    from mirascene.formats.images import read_image
    from mirascene.reconstruction.pipeline import SceneInput

    image = read_image(image_path)
    return SceneInput(image, np.zeros((0, *image.shape[:2]), bool), load_case_depth(case_dir))


def _check_arguments(args: argparse.Namespace) -> None:
    check_sampling_arguments(args)
    check_mask_arguments(args)
    if args.depth_weights and not args.depth_model:
        raise ValueError("--depth-weights goes with --depth-model")
    if args.depth_model and not args.depth_weights:
        raise ValueError(f"--depth-model {args.depth_model} needs --depth-weights DIR")
    if args.depth and args.depth_model:
        raise ValueError("give one depth source: --depth FILE or --depth-model, not both")
    if args.depth_scale is not None and not args.depth and (args.depth_model or not args.image):
        where = "--depth-model" if args.depth_model else "a case folder's depth (in metres)"
        raise ValueError(f"--depth-scale applies to a --depth file only, not to {where}")
    if not (args.image or args.masks):
        if not args.case:
            raise ValueError("give a case folder (or a folder of them), or --image and --masks")
        if args.depth or args.depth_model:
            raise ValueError("a case folder brings its own depth; --depth goes with --image")
        return
    if args.case and masks_mode(args) in ("auto", "sam") and not args.image:
        if args.depth or args.depth_model:
            raise ValueError("a case folder brings its own depth; --depth goes with --image")
        return  # a case folder segmented: its image and depth
    if args.case:
        raise ValueError("give a case folder or --image and --masks, not both")
    if not (args.image and args.masks):
        raise ValueError("--image and --masks go together")
    if not (args.depth or args.depth_model):
        raise ValueError("--image needs a depth source: --depth FILE or --depth-model")


def _summarise(name: str, dest: Path, report: dict) -> None:
    seg = report.get("stages", {}).get("segment")
    if seg is not None:
        how = "loaded" if seg["cached"] else f"{seg['seconds']:.2f} s"
        print(f"{name}: segment ({seg['method']}): {seg['masks']} masks ({how}) -> {dest}/masks")
    far = report.get("depth_far_pixels") or 0
    if far:  # the count is in report.json too
        what = "pixel" if far == 1 else "pixels"
        print(f"{name}: {far} far depth {what} flagged invalid (beyond the scene's depth)")
    bad = [o for o in report["objects"] if o["status"] != "ok"]
    for o in bad:
        print(f"{name}: object {o['index']:03d} {o['status']}: {o['message']}", file=sys.stderr)
    print(
        f"{name}: {len(report['objects']) - len(bad)} of {len(report['objects'])} objects -> {dest}"
    )
