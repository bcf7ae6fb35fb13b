"""The reconstruction pipeline on CPU: seconds per stage for one 5-object scene, model vs oracle.

One seeded scene of 5 objects is rendered with the data engine, as the demo renders its case
(:func:`mirascene.demos.scene.render_demo_case`: the ``tiny`` data preset, families the checkpoint
held out of training), at ``--image-size`` pixels (default the preset's 128). It is
reconstructed by :class:`mirascene.reconstruction.pipeline.Reconstructor` with two predictors,
measured side
by side in one run (their runs interleaved, so load on the machine hits both alike):

- ``model``: :class:`mirascene.reconstruction.predict.ModelPredictor` from ``--checkpoint``
(default the
  shipped :data:`mirascene.reconstruction.predict.DEFAULT_CHECKPOINT`; where that folder does not
  exist, a
  seeded random-weight ``tiny`` CoGenModel + SparseStructureVAE checkpoint is built in the temp
  folder, and the JSON says so). Random weights run the same network as trained ones, so
  ``predict`` is timed alike, but the later stages see other inputs: few correspondences survive,
  fits fail, and the random VAE's occupancy gives big meshes (the JSON lists, per object, the
  status, correspondences and mesh faces);
- ``oracle`` (the peer): :class:`mirascene.reconstruction.pipeline.OraclePredictor` with
``exact_mesh=False``
  at the model's occupancy resolution, so ``mesh`` runs marching cubes as it does for the model.

Per predictor: ``--repeats`` cold runs, each into a fresh stage cache (every stage computed and
stored), then the export stage (:func:`mirascene.reconstruction.outputs.write_reconstruction`); the
stage
seconds are ``Reconstruction.timings`` (a stage's compute plus its cache writes), the median over
the cold runs is reported; ``total`` is the wall time of one reconstruction plus its export
(it also holds the stage keys' hashing and the assembly). Then one warm rerun into the last cold
run's cache (every stage loaded, export written again). Ratios: model / oracle per stage and in
total, warm / cold total (the export is never cached: it is in the warm total too).

Last, ``align`` with ``solver="joint"`` against the independent per-object fits of the cold
runs: the joint solver reruns into each cold run's cache (its keys for crop .. correspond are the
same, so only align and mesh are computed), median align seconds. For the model and for the
oracle too: the joint solve runs only where at least 2 objects have a RANSAC fit, which a
random-weight model's CCMs rarely give.

Writes ``benchmarks/results/pipeline.json`` and prints a Markdown table.

    python benchmarks/pipeline.py [--repeats 3] [--image-size 128] [--checkpoint DIR] [--threads 1]
"""

from __future__ import annotations

import argparse
import sys

import common


def parse_args(argv=None) -> argparse.Namespace:
    p = common.parser(__doc__, "pipeline")
    p.add_argument("--repeats", type=int, default=3, help="cold runs per predictor (median)")
    p.add_argument(
        "--image-size", type=int, default=None, help="rendered view size (default: tiny's 128)"
    )
    p.add_argument("--objects", type=int, default=5, help="objects in the scene")
    p.add_argument(
        "--checkpoint", default=None, help="model folder (default: the shipped checkpoint)"
    )
    return p.parse_args(argv)


ARGS = parse_args()
common.pin_threads(ARGS.threads)

import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import torch

from mirascene.data.config import data_preset
from mirascene.demos.scene import held_out_families, render_demo_case
from mirascene.depth import load_case_depth
from mirascene.formats.cases import read_case
from mirascene.model import CoGenModel, SparseStructureVAE, tiny
from mirascene.reconstruction.outputs import write_reconstruction
from mirascene.reconstruction.pipeline import (
    OraclePredictor,
    ReconstructionConfig,
    Reconstructor,
    SceneInput,
)
from mirascene.reconstruction.predict import DEFAULT_CHECKPOINT, ModelPredictor, SamplingConfig
from mirascene.reconstruction.stages import STAGES
from mirascene.vis.tables import markdown_table

PREDICTORS = ("model", "oracle")
RANDOM_CHECKPOINT = "random tiny (no shipped checkpoint)"


def random_checkpoint(root: Path) -> Path:
    """A seeded random-weight ``tiny`` CCM checkpoint folder (as ``tests/demos/test_scene.py``
    builds)."""
    torch.manual_seed(ARGS.seed)
    cfg = tiny("ccm")
    model = CoGenModel(cfg)
    g = torch.Generator().manual_seed(ARGS.seed + 1)
    with torch.no_grad():  # zero-initialised output heads would make every CCM zero
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.05)
    model.save_pretrained(root)
    SparseStructureVAE(cfg.vae).save_pretrained(root / "vae")
    return root


def reconstruct(predictor, config, scene, out: Path) -> tuple[dict, float, object]:
    """One reconstruction into ``out/stages`` and its export into ``out``: per-stage seconds
    (export included), wall seconds of the two together, and the Reconstruction."""
    t0 = time.perf_counter()
    rec = Reconstructor(predictor, config, cache_dir=out / "stages")(scene)
    t1 = time.perf_counter()
    write_reconstruction(out, scene, rec)
    t2 = time.perf_counter()
    return {**rec.timings, "export": t2 - t1}, t2 - t0, rec


def computed(rec) -> dict:
    return {stage: r["computed"] for stage, r in rec.stages.items()}


def median(values) -> float:
    return float(statistics.median(values))


def main() -> int:
    torch.set_num_threads(ARGS.threads)
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        checkpoint = Path(ARGS.checkpoint) if ARGS.checkpoint else DEFAULT_CHECKPOINT
        label = str(checkpoint)
        if ARGS.checkpoint is None and not checkpoint.is_dir():
            checkpoint, label = random_checkpoint(tmp / "random-tiny"), RANDOM_CHECKPOINT
        families = held_out_families(checkpoint)
        t0 = time.perf_counter()
        case_dir = render_demo_case(
            tmp / "data", ARGS.seed, families, (ARGS.objects,) * 2, ARGS.image_size
        )
        render_s = time.perf_counter() - t0
        case = read_case(case_dir)
        depth = load_case_depth(case_dir)
        scene = SceneInput(case.image, case.masks, depth)

        model = ModelPredictor.from_checkpoint(checkpoint, SamplingConfig(seed=ARGS.seed), "cpu")
        oracle = OraclePredictor(
            [o.mesh for o in case.objects],
            [o.pose for o in case.objects],
            depth,
            occupancy_resolution=model.occupancy_resolution,
            exact_mesh=False,
        )
        predictors = {"model": model, "oracle": oracle}
        config = ReconstructionConfig(ccm_resolution=model.ccm_resolution)

        cold = {name: [] for name in PREDICTORS}  # (stage seconds, total seconds)
        recs = {}
        for r in range(ARGS.repeats):
            for name, predictor in predictors.items():
                stages, total, rec = reconstruct(predictor, config, scene, tmp / name / f"{r}")
                assert all(set(c) == set(range(len(rec.objects))) for c in computed(rec).values())
                cold[name].append((stages, total))
                recs[name] = rec
        warm = {}
        for name, predictor in predictors.items():
            out = tmp / name / f"{ARGS.repeats - 1}"
            stages, total, rec = reconstruct(predictor, config, scene, out)
            loaded = all(c == [] for c in computed(rec).values())
            warm[name] = {"stages_s": stages, "total_s": total, "every_stage_loaded": loaded}

        joint_config = dataclasses.replace(config, solver="joint")
        joint = {}  # per predictor: (align seconds per run, the last joint Reconstruction)
        for name, predictor in predictors.items():
            runs = []
            for r in range(ARGS.repeats):
                cache = tmp / name / f"{r}" / "stages"
                rec = Reconstructor(predictor, joint_config, cache_dir=cache)(scene)
                runs.append(rec.timings["align"])
            joint[name] = runs, rec

    stage_names = (*STAGES, "export")
    results = {}
    for name in PREDICTORS:
        rec = recs[name]
        results[name] = {
            "stages_s": {s: median(c[0][s] for c in cold[name]) for s in stage_names},
            "total_s": median(c[1] for c in cold[name]),
            "runs": [{"stages_s": c[0], "total_s": c[1]} for c in cold[name]],
            "warm": warm[name],
            "warm_over_cold_total": warm[name]["total_s"] / median(c[1] for c in cold[name]),
            "objects": [
                {
                    "status": o.status,
                    "correspondences": o.correspondences,
                    "mesh_faces": 0 if o.mesh is None else len(o.mesh.faces),
                }
                for o in rec.objects
            ],
            "placed": sum(o.status == "ok" for o in rec.objects),
        }
    m, o = results["model"], results["oracle"]
    ratios = {s: m["stages_s"][s] / o["stages_s"][s] for s in stage_names}
    ratios["total"] = m["total_s"] / o["total_s"]
    ratios["warm_total"] = m["warm"]["total_s"] / o["warm"]["total_s"]
    solver = {}
    for name in PREDICTORS:
        runs, rec = joint[name]
        independent = results[name]["stages_s"]["align"]
        fits_ok = sum(x.fit is not None and x.fit.ok for x in recs[name].objects)
        solver[name] = {
            "independent_align_s": independent,
            "joint_align_s": median(runs),
            "joint_runs_align_s": runs,
            "joint_over_independent": median(runs) / independent,
            "joint_solve_ran": fits_ok >= 2,  # else the joint solver keeps the RANSAC fits
            "joint_computed": computed(rec),
            "joint_placed": sum(x.status == "ok" for x in rec.objects),
        }
    image_size = ARGS.image_size or data_preset("tiny").image_size
    result = {
        "benchmark": "pipeline",
        "machine": common.machine(ARGS.threads, torch=torch.__version__),
        "settings": vars(ARGS),
        "checkpoint": label,
        "families": list(families),
        "image_size": image_size,
        "objects": len(case.objects),
        "ccm_resolution": model.ccm_resolution,
        "occupancy_resolution": model.occupancy_resolution,
        "sampling_steps": model.model.config.flow.steps,
        "render_case_s": render_s,
        **results,
        "model_over_oracle": ratios,
        "solver": solver,
        "wall_s": time.perf_counter() - t_start,
    }
    common.write_json(ARGS.out, result)

    rows = [
        {"stage": s, "model": m["stages_s"][s], "oracle": o["stages_s"][s], "ratio": ratios[s]}
        for s in stage_names
    ]
    rows.append({"stage": "total", "model": m["total_s"], "oracle": o["total_s"]})
    rows.append(
        {"stage": "warm rerun total", "model": m["warm"]["total_s"], "oracle": o["warm"]["total_s"]}
    )
    rows[-2]["ratio"], rows[-1]["ratio"] = ratios["total"], ratios["warm_total"]
    print(
        f"## One {image_size} x {image_size} scene, {len(case.objects)} objects, CPU, "
        f"{ARGS.threads} thread; checkpoint: {label}\n"
        f"median of {ARGS.repeats} cold runs; placed: model {m['placed']}, oracle {o['placed']}\n"
    )
    print(
        markdown_table(
            rows,
            [
                ("stage", "stage", "{}"),
                ("model", "model (s)", "{:.3f}"),
                ("oracle", "oracle (s)", "{:.3f}"),
                ("ratio", "model / oracle", "{:.2f}"),
            ],
        )
    )
    print(
        f"\nwarm / cold total: model {m['warm_over_cold_total']:.3f}, "
        f"oracle {o['warm_over_cold_total']:.3f}"
    )
    for name in PREDICTORS:
        v = solver[name]
        note = "" if v["joint_solve_ran"] else " (under 2 RANSAC fits: no joint solve)"
        print(
            f"{name} align: independent {v['independent_align_s']:.3f} s, "
            f"joint {v['joint_align_s']:.3f} s (x {v['joint_over_independent']:.2f}){note}"
        )
    print(f"wrote {ARGS.out} in {result['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
