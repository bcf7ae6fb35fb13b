"""The numbers of MODEL_CARD.md: a CCM checkpoint on seen and held-out families, every model
number beside its trivial peer measured in the same run.

1. Mean shape (the occupancy peer), from *training* data only: the object views of
   ``--train-data`` (held-out families dropped) or, by default, ``--train-count`` object views the
   data engine makes again with the training seed and families that the checkpoint's
   ``training.json`` records (``data.objects``; else seed 1 and every family but the held-out
   ones, as ``scripts/train_tiny.sh``). ``mirascene.train.validate.fit_mean_shape`` thresholds
   their mean occupancy at the level with the best mean IoU on that training sample.
2. Validation data is made again from the seeds ``training.json`` records (object views: seed 3,
   64 views of every family; scene views: seed 4, 16 scenes) and split into the held-out
   families and the rest. On each split ``validate_cogen`` gives the model's numbers and their
   peers on the same batch: occupancy IoU / the mean shape's; CCM L1 / that of ``C = 0``; pose
   box 3D-IoU (the pipeline's correspondence filters and RANSAC, failed fits scoring 0) / the
   CCM-free pose (centroid, extent, upright rotation); and the share of failed fits. The
   held-out families hold few of those views (11 object views), so ``--held-out-views`` more
   object views are made of the held-out families alone (seed ``HELD_OUT_SEED``, no family in
   training) and validated the same way, as a whole and one family at a time.
3. End to end: ``--scenes`` demo scenes (seeds 0..n-1, held-out families only) reconstructed by
   ``mirascene.demos.scene.run_demo`` with the model and with the oracle (ground-truth CCM and
   occupancy
   through the same later stages: the peer). Each ``scene.glb`` is scored as
   ``mira-scene evaluate`` scores it (``mirascene.evaluate.protocol.evaluate_case``, paper
   settings) and the scenes are averaged with ``summarize``; the table gives both runs, the
   objects placed and the ratio model / oracle. (``run_demo``'s own scores, which this does
   not use, are computed with few samples to save time.)

Writes ``benchmarks/results/model_card.json`` and prints Markdown tables.

    python benchmarks/model_card.py [--checkpoint DIR] [--scenes 10] [--train-count 256]
        [--train-data DIR] [--held-out-views 128] [--threads 2]
"""

from __future__ import annotations

import sys

import common

p = common.parser(__doc__, "model_card")
p.add_argument("--checkpoint", help="a ccm checkpoint (default: the shipped one)")
p.add_argument("--scenes", type=int, default=10, help="end-to-end demo scenes (default: 10)")
p.add_argument(
    "--train-count", type=int, default=256, help="training object views for the mean shape"
)
p.add_argument("--train-data", help="object views of the training set (default: generate them)")
p.add_argument("--val-count", type=int, help="validation views of each kind (default: recorded)")
p.add_argument(
    "--held-out-views", type=int, default=128, help="object views of held-out families only"
)
p.add_argument("--work", help="where data and reconstructions go (default: a temp dir)")
ARGS = p.parse_args()
common.pin_threads(ARGS.threads)

import dataclasses
import json
import math
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.data import default_collate

from mirascene.assets import AssetLibrary
from mirascene.data.config import data_preset
from mirascene.data.dataset import SampleDataset
from mirascene.data.generate import generate
from mirascene.demos.scene import held_out_families, run_demo
from mirascene.evaluate.protocol import METRICS, EvaluationConfig, evaluate_case, summarize
from mirascene.reconstruction.predict import DEFAULT_CHECKPOINT, load_checkpoint
from mirascene.train.validate import fit_mean_shape, validate_cogen
from mirascene.vis.tables import markdown_table

HIGHER = {"fscore", "iou_3d", "iou_2d"}
HELD_OUT_SEED = 5
"""Data-engine seed of the held-out-only object views (training used 1 and 2, validation 3
and 4)."""
DEMO_EVALUATION = EvaluationConfig(samples=256, emd_samples=16, silhouettes=False)
"""``run_demo``'s own scoring, unused here (the scenes are scored again with the paper's)."""


def training_record(checkpoint: Path) -> dict:
    path = checkpoint / "training.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def training_mean_shape(work: Path, record: dict, held_out) -> tuple:
    """The mean shape of ``--train-count`` training object views and a description of them."""
    if ARGS.train_data:
        root, source = Path(ARGS.train_data), f"{ARGS.train_data}"
    else:
        spec = record.get("data", {}).get("objects", {})
        seed = int(spec.get("seed", 1))
        if spec.get("families"):
            library = AssetLibrary(families=spec["families"])
        else:
            library = AssetLibrary(exclude_families=held_out)
        root, source = work / "train-objects", f"data engine, objects, seed {seed}"
        if not (root / "dataset.json").is_file():
            cfg = data_preset(spec.get("preset", "tiny"))
            generate("objects", root, ARGS.train_count, cfg, library, seed=seed, progress=False)
    data = SampleDataset(root)
    keep = [i for i, e in enumerate(data.entries) if e["family"] not in set(held_out)]
    if ARGS.train_count > 0:
        keep = keep[: ARGS.train_count]
    if not keep:
        raise ValueError(f"{root}: no training sample outside the held-out families")
    occupancy = torch.stack([torch.from_numpy(data.sample(i).occupancy) for i in keep])
    shape = fit_mean_shape(occupancy)
    families = sorted({data.entries[i]["family"] for i in keep})
    info = {"source": source, "samples": shape.samples, "families": families}
    info |= {"level": shape.level, "train_iou": shape.train_iou}
    return shape, info


def validation_split(root: Path, families, exclude, model, vae, mean_shape) -> dict:
    data = SampleDataset(root, families, exclude, model.config.layout.coord_cube_resolution)
    if len(data) == 0:
        return {"samples": 0}
    batch = default_collate([data[i] for i in range(len(data))])
    steps = model.config.flow.steps
    v = validate_cogen(model, vae, batch, steps, ARGS.seed, mean_shape=mean_shape.occupancy)
    return {"samples": len(data), **dataclasses.asdict(v)}


def end_to_end(work: Path) -> tuple[list, list]:
    """Per-scene rows of both runs and their summaries (see the module docstring)."""
    results, rows, placed = {}, [], {}
    for s in range(ARGS.scenes):
        demo = run_demo(
            work / "scenes" / f"seed{s}",
            seed=s,
            checkpoint=ARGS.checkpoint,
            evaluation=DEMO_EVALUATION,
        )
        for r in demo.runs:
            res = evaluate_case(demo.case, r.out / "scene.glb", index=s, config=EvaluationConfig())
            results.setdefault(r.name, []).append(res)
            done = placed.setdefault(r.name, [0, 0])
            done[0], done[1] = done[0] + r.reconstructed, done[1] + r.objects
            row = {"run": r.name, "seed": s, "placed": f"{r.reconstructed}/{r.objects}"}
            row |= {"error": res.error, **res.means()}
            rows.append(row)
        print(f"scene seed {s}: done in {demo.seconds:.1f} s", file=sys.stderr)
    summary = []
    for name, res in results.items():
        sm = summarize(res)
        row = {"run": name, "placed": f"{placed[name][0]}/{placed[name][1]}"}
        row |= {"scenes": sm.scenes, "errors": sm.errors, "objects": sm.objects, **sm.means}
        if hasattr(sm, "placed"):  # evaluate's own count (it scores unplaced objects too)
            row["evaluate_placed"] = f"{sm.placed}/{sm.objects}"
        summary.append(row)
    if {"model", "oracle"} <= set(results):
        model, oracle = (next(r for r in summary if r["run"] == n) for n in ("model", "oracle"))
        ratio = {"run": "model / oracle", "placed": ""}
        ratio |= {m: _ratio(model[m], oracle[m]) for m in METRICS}
        summary.append(ratio)
    return rows, summary


def table(rows: list[dict], columns: list) -> str:
    """:func:`markdown_table` with a dash for a missing, None or NaN cell."""

    def cell(value, fmt: str) -> str:
        missing = value is None or (isinstance(value, float) and not math.isfinite(value))
        return "–" if missing else fmt.format(value)

    cells = [{k: cell(r.get(k), fmt) for k, _, fmt in columns} for r in rows]
    return markdown_table(cells, [(k, title, "{}") for k, title, _ in columns])


def _ratio(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b != 0 else float("nan")


def main() -> None:
    torch.set_num_threads(ARGS.threads)
    checkpoint = Path(ARGS.checkpoint or DEFAULT_CHECKPOINT)
    record = training_record(checkpoint)
    held_out = held_out_families(checkpoint)
    seeds = record.get("validation_seeds", {"objects": 3, "scenes": 4})
    counts = record.get("validation_counts", {"objects": 64, "scenes": 16})
    if ARGS.val_count:
        counts = {k: ARGS.val_count for k in counts}
    model, vae = load_checkpoint(checkpoint)
    model.eval()
    vae.eval()
    work = Path(ARGS.work or tempfile.mkdtemp(prefix="mirascene-card-"))
    t0 = time.perf_counter()

    shape, shape_info = training_mean_shape(work, record, held_out)
    print(f"mean shape: {shape_info}", file=sys.stderr)
    validation = []
    for kind in ("objects", "scenes"):
        root = work / f"val-{kind}"
        if not (root / "dataset.json").is_file():
            cfg = data_preset("tiny")
            generate(kind, root, counts[kind], cfg, AssetLibrary(), seed=seeds[kind], progress=0)
        for split, fam, exc in (("seen", None, held_out), ("held-out", held_out, ())):
            row = validation_split(root, fam, exc, model, vae, shape)
            validation.append({"data": f"{kind} (seed {seeds[kind]})", "split": split, **row})
            print(f"validated {kind} / {split}: {row}", file=sys.stderr)
    if ARGS.held_out_views > 0:
        root = work / "val-held-out-objects"
        if not (root / "dataset.json").is_file():
            library = AssetLibrary(families=held_out)
            generate("objects", root, ARGS.held_out_views, data_preset("tiny"), library,
                     seed=HELD_OUT_SEED, progress=0)  # fmt: skip
        row = validation_split(root, held_out, (), model, vae, shape)
        data = f"objects, held-out families only (seed {HELD_OUT_SEED})"
        validation.append({"data": data, "split": "held-out", **row})
        print(f"validated held-out-only objects: {row}", file=sys.stderr)
        for family in held_out:  # the same views, one family at a time
            row = validation_split(root, [family], (), model, vae, shape)
            validation.append({"data": f"{data}: {family}", "split": family, **row})
    t_val = time.perf_counter() - t0
    scenes, summary = end_to_end(work)

    result = {
        "machine": common.machine(ARGS.threads, torch=torch.__version__),
        "checkpoint": str(checkpoint),
        "held_out_families": list(held_out),
        "seconds": time.perf_counter() - t0,
        "validation_seconds": t_val,
        "mean_shape": shape_info,
        "validation": validation,
        "scenes": scenes,
        "summary": summary,
    }
    common.write_json(ARGS.out, result)
    print(table([r for r in validation if r["samples"]], VALIDATION_COLUMNS))
    print()
    cols = [("run", "Run", "{}"), ("placed", "Placed (demo)", "{}")]
    cols += [("evaluate_placed", "Placed (evaluate)", "{}"), ("scenes", "Scenes", "{}")]
    cols += [(m, m + (" ↑" if m in HIGHER else " ↓"), "{:.3f}") for m in METRICS]
    print(table(summary, cols))
    print(f"\nwrote {ARGS.out} in {result['seconds']:.0f} s (data in {work})")


VALIDATION_COLUMNS = [
    ("data", "Data", "{}"),
    ("split", "Families", "{}"),
    ("samples", "Samples", "{}"),
    ("occupancy_iou", "Occupancy IoU ↑", "{:.3f}"),
    ("mean_shape_iou", "peer: mean shape", "{:.3f}"),
    ("ccm_l1", "CCM L1 ↓", "{:.4f}"),
    ("zero_ccm_l1", "peer: C = 0", "{:.4f}"),
    ("ccm_l1_symmetric", "CCM L1 up to the shape's symmetry", "{:.4f}"),
    ("ccm_l1_best_yaw", "CCM L1 at its best yaw", "{:.4f}"),
    ("pose_iou", "Pose box 3D-IoU ↑", "{:.3f}"),
    ("ccm_free_pose_iou", "peer: CCM-free pose", "{:.3f}"),
    ("failed_fits", "Failed fits", "{:.1%}"),
]
"""Each model number, then its peer from the same batch."""


if __name__ == "__main__":
    main()
