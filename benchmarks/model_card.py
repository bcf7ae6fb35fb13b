"""The numbers of MODEL_CARD.md: a CCM checkpoint on seen and held-out families.

1. Validation data is made again by the data engine from the seeds the checkpoint's
   ``training.json`` records (object views: seed 3, 64 views of every family; scene views:
   seed 4, 16 scenes), then split into the families held out of training and the rest. On each
   split it runs the training-time validation (``mirascene.train.validate.validate_cogen``:
   occupancy IoU of the sampled geometry, CCM L1 on valid pixels, box 3D-IoU of the pose that
   RANSAC + Umeyama recover from the sampled CCM), next to the CCM L1 of the constant
   prediction ``C = 0`` (what a model that learned nothing about the layout would score).
2. ``--scenes`` demo scenes (seeds 0..n-1, held-out families only) are reconstructed with the
   model and with the oracle (ground-truth CCM and occupancy at the model's resolution: the
   peer, measured in the same run) and scored with the paper's protocol; the table gives both
   and the ratio model / oracle.

Writes ``benchmarks/results/model_card.json`` and prints Markdown tables.

    python benchmarks/model_card.py [--checkpoint DIR] [--scenes 5] [--threads 2]
"""

from __future__ import annotations

import sys

import common

p = common.parser(__doc__, "model_card")
p.add_argument("--checkpoint", help="a ccm checkpoint (default: the shipped one)")
p.add_argument("--scenes", type=int, default=5, help="end-to-end demo scenes")
p.add_argument("--work", help="where data and reconstructions go (default: a temp dir)")
ARGS = p.parse_args()
common.pin_threads(ARGS.threads)

import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import default_collate

from mirascene.assets import AssetLibrary
from mirascene.config import data_preset
from mirascene.data.dataset import SampleDataset
from mirascene.data.generate import generate
from mirascene.demo import held_out_families, run_demo
from mirascene.evaluate.protocol import METRICS
from mirascene.predict import DEFAULT_CHECKPOINT, load_checkpoint
from mirascene.report import markdown_table
from mirascene.train.validate import validate_cogen

HIGHER = {"fscore", "iou_3d", "iou_2d"}


def training_record(checkpoint: Path) -> dict:
    path = checkpoint / "training.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def validation_split(root: Path, families, exclude, model, vae, seed: int) -> dict:
    data = SampleDataset(root, families, exclude, model.config.layout.coord_cube_resolution)
    if len(data) == 0:
        return {"samples": 0}
    batch = default_collate([data[i] for i in range(len(data))])
    steps = model.config.flow.steps
    v = validate_cogen(model, vae, batch, steps, seed)
    valid = batch["ccm_valid"].bool().expand_as(batch["ccm"])
    zero_l1 = float(batch["ccm"].abs()[valid].mean())  # the error of predicting C = 0
    return {"samples": len(data), **dataclasses.asdict(v), "zero_ccm_l1": zero_l1}


def main() -> None:
    torch.set_num_threads(ARGS.threads)
    checkpoint = Path(ARGS.checkpoint or DEFAULT_CHECKPOINT)
    record = training_record(checkpoint)
    held_out = held_out_families(checkpoint)
    seeds = record.get("validation_seeds", {"objects": 3, "scenes": 4})
    counts = record.get("validation_counts", {"objects": 64, "scenes": 16})
    model, vae = load_checkpoint(checkpoint)
    work = Path(ARGS.work or tempfile.mkdtemp(prefix="mirascene-card-"))
    t0 = time.perf_counter()

    validation = []
    for kind in ("objects", "scenes"):
        root = work / f"val-{kind}"
        if not (root / "dataset.json").is_file():
            cfg = data_preset("tiny")
            generate(kind, root, counts[kind], cfg, AssetLibrary(), seed=seeds[kind], progress=0)
        for split, fam, exc in (("seen", None, held_out), ("held-out", held_out, ())):
            row = validation_split(root, fam, exc, model, vae, ARGS.seed)
            validation.append({"data": f"{kind} (seed {seeds[kind]})", "split": split, **row})
            print(f"validated {kind} / {split}: {row}", file=sys.stderr)

    scenes = {"model": [], "oracle": []}
    for s in range(ARGS.scenes):
        demo = run_demo(work / "scenes" / f"seed{s}", seed=s, checkpoint=ARGS.checkpoint)
        for r in demo.runs:
            row = {"seed": s, "reconstructed": r.reconstructed, "objects": r.objects}
            row |= {m: r.result.mean(m) for m in METRICS} if r.result.error is None else {}
            scenes[r.name].append(row)
        print(f"scene seed {s}: done in {demo.seconds:.1f} s", file=sys.stderr)

    summary = []
    for name, rows in scenes.items():
        ok = [r for r in rows if "iou_3d" in r]
        means = {m: float(np.nanmean([r[m] for r in ok])) if ok else float("nan") for m in METRICS}
        done = sum(r["reconstructed"] for r in rows), sum(r["objects"] for r in rows)
        summary.append({"run": name, "objects": f"{done[0]}/{done[1]}", **means})
    ratio = {"run": "model / oracle", "objects": ""}
    ratio |= {m: summary[0][m] / summary[1][m] for m in METRICS}
    summary.append(ratio)

    result = {
        "machine": common.machine(ARGS.threads, torch=torch.__version__),
        "checkpoint": str(checkpoint),
        "held_out_families": list(held_out),
        "seconds": time.perf_counter() - t0,
        "validation": validation,
        "scenes": scenes,
        "summary": summary,
    }
    common.write_json(ARGS.out, result)
    cols = [("data", "Data", "{}"), ("split", "Families", "{}"), ("samples", "Samples", "{}")]
    cols += [("occupancy_iou", "Occupancy IoU ↑", "{:.3f}"), ("ccm_l1", "CCM L1 ↓", "{:.4f}")]
    cols += [("zero_ccm_l1", "L1 of C = 0", "{:.4f}"), ("pose_iou", "Pose box 3D-IoU ↑", "{:.3f}")]
    print(markdown_table([r for r in validation if r["samples"]], cols))
    print()
    mcols = [("run", "Run", "{}"), ("objects", "Objects", "{}")]
    mcols += [(m, m + (" ↑" if m in HIGHER else " ↓"), "{:.3f}") for m in METRICS]
    print(markdown_table(summary, mcols))
    print(f"\nwrote {ARGS.out} in {result['seconds']:.0f} s (data in {work})")


if __name__ == "__main__":
    main()
