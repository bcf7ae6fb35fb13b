"""Copy a finished fine-tune run into a shippable checkpoint folder, with its training record.

    python scripts/ship_checkpoint.py WORK DEST [--steps N] [--guidance-scale W]
        [--layout-temperature TAU] [--align-alpha A]

WORK is the folder of ``scripts/train_tiny.sh`` (``objects/``, ``scenes/``, ``vae/``,
``pretrain/``, ``finetune/``); DEST gets ``config.json``, ``model.safetensors`` (the run's EMA
weights when it kept an EMA), ``vae/`` (no optimizer state) and ``training.json``: the data
seeds and counts, the held-out families, each stage's steps, wall time and last validation, all
read from the run folders themselves.
The sampler options, when given, replace the ``flow`` settings of the shipped ``config.json``
(the sampler the checkpoint's users get by default; docs/training-notes.md says how each was
chosen); ``--align-alpha`` sets ``layout.align_alpha``, the RANSAC inlier tolerance the
pipeline uses for the checkpoint's CCMs. It also writes ``checksums.json``, the SHA-256 of the
config and weight files, which :func:`mirascene.reconstruction.predict.load_checkpoint` checks
on every load.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from mirascene.model.checkpoint import write_checksums
from mirascene.train.metrics import read_metrics


def stage_record(run: Path) -> dict:
    cfg = json.loads((run / "config.json").read_text())["train"]
    rows = read_metrics(run)
    val = [r for r in rows if any(k.startswith("val/") for k in r)]
    train_rows = [r for r in rows if "loss" in r]
    return {
        "steps": train_rows[-1]["step"] if train_rows else 0,
        "configured_steps": cfg["steps"],
        "batch_size": cfg["batch_size"],
        "lr": [cfg["lr"], cfg["final_lr"]],
        "seed": cfg["seed"],
        "ema_decay": cfg.get("ema_decay", 0.0),
        "final_loss": train_rows[-1]["loss"] if train_rows else None,
        "validation": val,
        "median_samples_per_s": float(np.median([r["samples_per_s"] for r in train_rows[1:]])),
    }


def data_record(root: Path) -> dict:
    d = json.loads((root / "dataset.json").read_text())
    return {k: d.get(k) for k in ("kind", "preset", "seed", "count", "families")}


STAGES = ("vae", "pretrain", "finetune")


def _is_run(folder: Path) -> bool:
    return (folder / "metrics.jsonl").is_file()


def _previous_record(dest: Path) -> dict:
    path = dest / "training.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def main(
    work: Path, dest: Path, sampler: dict | None = None, align_alpha: float | None = None
) -> None:
    finetune = work / "finetune"
    dest.mkdir(parents=True, exist_ok=True)
    config = json.loads((finetune / "config.json").read_text())
    config["config"]["flow"] |= sampler or {}
    if align_alpha is not None:
        config["config"]["layout"]["align_alpha"] = align_alpha
    (dest / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    weights = finetune / "ema.safetensors"
    if not weights.is_file():
        weights = finetune / "model.safetensors"
    shutil.copy2(weights, dest / "model.safetensors")
    shutil.copytree(finetune / "vae", dest / "vae", dirs_exist_ok=True)
    data = {k: data_record(work / k) for k in ("objects", "scenes", "val-objects", "val-scenes")}
    all_families = set(data["val-objects"]["families"])
    held_out = sorted(all_families - set(data["objects"]["families"]))
    record = {
        "trained_by": "scripts/train_tiny.sh (see MODEL_CARD.md)",
        "held_out_families": held_out,
        "data": data,
        "validation_seeds": {k: data[f"val-{k}"]["seed"] for k in ("objects", "scenes")},
        "validation_counts": {k: data[f"val-{k}"]["count"] for k in ("objects", "scenes")},
        "stages": {s: stage_record(work / s) for s in STAGES if _is_run(work / s)},
    }
    # a stage whose folder holds only weights (copied from the previous checkpoint, as the VAE
    # when its stage did not change) keeps the previous checkpoint's record of it
    previous = _previous_record(dest)
    for s in STAGES:
        if s not in record["stages"]:
            if s not in previous.get("stages", {}):
                raise SystemExit(f"{work / s}: not a training run, and {dest} has no record of it")
            record["stages"][s] = {**previous["stages"][s], "reused_from_previous": True}
    (dest / "training.json").write_text(json.dumps(record, indent=1) + "\n")
    write_checksums(dest)  # checksums.json: verified whenever the checkpoint is loaded
    size = sum(f.stat().st_size for f in dest.rglob("*") if f.is_file())
    print(f"wrote {dest} ({size / 1e6:.1f} MB); held out: {', '.join(held_out)}")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("work", type=Path)
    p.add_argument("dest", type=Path)
    p.add_argument("--steps", type=int, help="Euler steps of the shipped sampler")
    p.add_argument("--guidance-scale", type=float, help="its geometry guidance scale")
    p.add_argument("--layout-temperature", type=float, help="its layout temperature")
    p.add_argument("--align-alpha", type=float, help="RANSAC inlier tolerance of its CCMs")
    a = p.parse_args()
    sampler = {
        "steps": a.steps,
        "guidance_scale": a.guidance_scale,
        "layout_temperature": a.layout_temperature,
    }
    main(a.work, a.dest, {k: v for k, v in sampler.items() if v is not None}, a.align_alpha)
