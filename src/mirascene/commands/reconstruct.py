"""``mira-scene reconstruct``: image + masks + depth in, a posed compositional scene out.

    mira-scene reconstruct CASE_DIR --out DIR --oracle [--solver independent|joint]
    mira-scene reconstruct CASES_DIR --out DIR --oracle [--shard i/n]     (one folder per case)
    mira-scene reconstruct --image IMG --masks M0.png M1.png ... --depth D.npy --fov 60 --out DIR

``--oracle`` reads the CCM and the occupancy off a case's ground truth (``gt/scene_camera.glb``),
so every other stage runs before the trained checkpoint ships.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mirascene.cli import positive_float, positive_int, shard_arg
from mirascene.shard import Shard


def register(sub) -> None:
    p = sub.add_parser(
        "reconstruct",
        help="reconstruct a posed compositional scene from an image, masks and depth",
        description="Crop, predict, paste, correspond, align, mesh, assemble and export.",
    )
    p.add_argument("case", nargs="?", metavar="CASE_DIR", help="a case folder, or a folder of them")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--image", metavar="IMG", help="input image (instead of a case folder)")
    p.add_argument("--masks", nargs="+", metavar="MASK", help="one binary PNG per object")
    p.add_argument("--depth", metavar="FILE", help="depth map (.npy, or 16-bit .png)")
    p.add_argument("--depth-scale", type=positive_float, default=1e-3, help="PNG depth unit")
    p.add_argument("--fov", type=positive_float, metavar="DEG", help="horizontal field of view")
    p.add_argument("--intrinsics", metavar="FILE", help="3 x 3 intrinsics (.npy or text)")
    p.add_argument("--oracle", action="store_true", help="ground-truth CCM and occupancy")
    p.add_argument("--checkpoint", metavar="DIR", help="a trained model (not shipped yet)")
    p.add_argument("--solver", choices=("independent", "joint"), default="independent")
    p.add_argument("--ccm-resolution", type=positive_int, default=296, help="crop size R")
    p.add_argument("--occupancy-resolution", type=positive_int, default=64, help="oracle N")
    p.add_argument(
        "--oracle-mesh",
        choices=("gt", "occupancy"),
        default="gt",
        help="oracle meshes: the GT mesh, or marching cubes of its occupancy (default: gt)",
    )
    p.add_argument("--shard", type=shard_arg, default=Shard(), metavar="i/n")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from mirascene.data.cases import find_cases

    if not args.oracle:
        raise ValueError(
            "no trained checkpoint ships yet (the training issue makes one); pass --oracle to "
            "run every other stage from a case's ground truth"
        )
    if args.image:
        raise ValueError("--image needs a checkpoint; --oracle works on case folders only")
    if not args.case:
        raise ValueError("give a case folder (or a folder of case folders)")
    root = Path(args.case)
    cases = [root] if (root / "input" / "scene.png").is_file() else find_cases(root)
    if not cases:
        raise ValueError(f"{root}: no case folders (input/scene.png) found")
    out = Path(args.out)
    for j in args.shard.items(len(cases)):
        case_dir = cases[j]
        dest = out if len(cases) == 1 else out / case_dir.name
        report = reconstruct_case(case_dir, dest, args)
        bad = [o for o in report["objects"] if o["status"] != "ok"]
        for o in bad:
            print(
                f"{case_dir.name}: object {o['index']:03d} {o['status']}: {o['message']}",
                file=sys.stderr,
            )
        print(
            f"{case_dir.name}: {len(report['objects']) - len(bad)} of "
            f"{len(report['objects'])} objects -> {dest}"
        )
    return 0


def reconstruct_case(case_dir: Path, dest: Path, args: argparse.Namespace) -> dict:
    """Oracle reconstruction of one case folder into ``dest``; returns the report."""
    from mirascene.data.cases import read_case
    from mirascene.depth import load_case_depth
    from mirascene.outputs import write_reconstruction
    from mirascene.pipeline import OraclePredictor, ReconstructionConfig, Reconstructor, SceneInput

    case = read_case(case_dir)
    if case.objects is None:
        raise ValueError(f"{case_dir / 'gt' / 'scene_camera.glb'}: --oracle needs ground truth")
    depth = load_case_depth(case_dir)
    predictor = OraclePredictor(
        [o.mesh for o in case.objects],
        [o.pose for o in case.objects],
        depth,
        case.masks,
        args.occupancy_resolution,
        exact_mesh=args.oracle_mesh == "gt",
    )
    config = ReconstructionConfig(ccm_resolution=args.ccm_resolution, solver=args.solver)
    scene = SceneInput(case.image, case.masks, depth)
    return write_reconstruction(dest, scene, Reconstructor(predictor, config)(scene))
