"""Training speed of ``tiny`` on CPU: samples per second, the original loop against the new.

Generates ``--samples`` object views with the data engine (``tiny`` sizes, procedural assets,
seed ``--seed``), then runs ``--steps`` steps of each stage (``vae`` and ``pretrain`` with the
CCM layout) in several set-ups, each as one plain process or as two processes under
``torch.distributed.run`` (gloo, DistributedDataParallel):

- ``old``: the original loop (``preload=False``, ``fused_optimizer=False``): every batch read
  from disk and, for pre-training, encoded by the frozen VAE at every step;
- ``new``: data in memory with the latents encoded once, fused AdamW (the ``tiny`` preset);
- ``compiled``: ``new`` with the transformer's blocks under ``torch.compile``
  (``compile_blocks``; pre-training only, the VAE stage has no such blocks). The compile runs
  in the first step, inside the warm-up interval, so it counts in ``wall_s`` but not in the rate.

Both loops run the current model code (its fused kernels included, so ``old`` is a little
faster than the loop it was first measured as); ``tests/train/test_fast_path.py`` checks those
kernels against the original formulas.

Same model, same seed: where old and new compute the same thing (same batch, same processes) the
losses of their first log interval are compared (``loss_delta``). Samples per second count every
process (global batch / step time) and come from the run's ``metrics.jsonl``, the first log
interval (warm-up) left out; ``wall_s`` is the whole run (start-up, preload, steps, one
validation). ``speedup`` divides each row's rate by the best ``old`` rate of
its stage. With ``--repeats R`` every set-up runs in each of ``R`` interleaved passes and keeps
its best pass (old and new alike). Validation is not timed (it runs once, at the end).

Writes ``benchmarks/results/train.json`` and prints a Markdown table.

    python benchmarks/train.py [--steps 12] [--samples 64] [--threads 1] [--stages pretrain]
"""

from __future__ import annotations

import argparse
import os
import sys

import common


def parse_args(argv=None) -> argparse.Namespace:
    p = common.parser(__doc__, "train")
    p.add_argument("--steps", type=int, default=12, help="steps per run (a third is warm-up)")
    p.add_argument("--samples", type=int, default=64, help="generated training samples")
    p.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="passes over all set-ups (interleaved, so a change of machine load hits every loop); "
        "each row keeps its best pass",
    )
    p.add_argument("--stages", nargs="+", default=["vae", "pretrain"], choices=["vae", "pretrain"])
    p.add_argument("--worker", nargs=5, help=argparse.SUPPRESS)
    return p.parse_args(argv)


ARGS = parse_args()
common.pin_threads(ARGS.threads)

import dataclasses
import subprocess
import tempfile
import time
from pathlib import Path

import torch

from mirascene.train.metrics import read_metrics
from mirascene.vis.tables import markdown_table

SETUPS = (  # (loop, processes, threads per process, batch per process)
    ("old", 1, 1, 4),
    ("old", 2, 1, 4),
    ("new", 1, 1, 4),
    ("new", 2, 1, 4),
    ("new", 2, 1, 8),
    ("new", 1, 2, 16),  # scripts/train_tiny.sh
    ("compiled", 1, 1, 4),  # the twin of old 1 x 4: same losses
    ("compiled", 2, 1, 8),
    ("compiled", 1, 2, 16),
)
SKIP = {("vae", "compiled")}  # compile_blocks only acts on the co-generation transformer


def worker(data: str, run: str, stage: str, loop: str, batch: str) -> None:
    """One training process (of a plain run or of torchrun's)."""
    from mirascene.model import tiny
    from mirascene.train import train_preset
    from mirascene.train.loop import DataSpec, train

    torch.set_num_threads(ARGS.threads)
    cfg = dataclasses.replace(
        train_preset("tiny", stage, "ccm"),
        preload=loop != "old",
        fused_optimizer=loop != "old",
        compile_blocks=loop == "compiled",
        steps=ARGS.steps,
        batch_size=int(batch),
        log_every=max(ARGS.steps // 3, 1),
        val_every=0,
        val_samples=1,
        val_sampling_steps=1,
        checkpoint_every=ARGS.steps,
        seed=ARGS.seed,
    )
    train(cfg, tiny("ccm"), DataSpec(data), run, progress=False)


def measure(data: str, root: Path, stage: str, setup: tuple, rep: int = 0) -> dict:
    loop, processes, threads, batch = setup
    run = root / f"{stage}-{loop}-{processes}x{threads}-b{batch}-{rep}"
    me = [os.path.abspath(__file__), "--threads", str(threads), "--seed", str(ARGS.seed)]
    me += ["--steps", str(ARGS.steps)]
    me += ["--worker", data, os.fspath(run), stage, loop, str(batch)]
    cmd = [sys.executable, *me]
    if processes > 1:
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
        cmd += ["--nproc_per_node", str(processes), *me]
    started = time.perf_counter()
    subprocess.run(cmd, check=True, env={**os.environ, "OMP_NUM_THREADS": str(threads)})
    wall = time.perf_counter() - started
    records = [r for r in read_metrics(run) if "samples_per_s" in r]
    rates = [r["samples_per_s"] for r in records][1:]
    rate = sum(rates) / len(rates)
    return {
        "loop": loop,
        "stage": stage,
        "processes": processes,
        "threads_per_process": threads,
        "batch_per_process": batch,
        "samples_per_s": rate,
        "first_loss": records[0]["loss"],
        "wall_s": wall,
    }


def compare(rows: list[dict]) -> None:
    """Speed-ups over the best old rate of the stage; loss deltas of matching set-ups."""
    for r in rows:
        old = [o for o in rows if o["loop"] == "old" and o["stage"] == r["stage"]]
        r["speedup"] = r["samples_per_s"] / max(o["samples_per_s"] for o in old)
        twin = [
            o
            for o in old
            if (o["processes"], o["batch_per_process"]) == (r["processes"], r["batch_per_process"])
        ]
        r["loss_delta"] = abs(r["first_loss"] - twin[0]["first_loss"]) if twin else None


def main() -> None:
    if ARGS.worker:
        worker(*ARGS.worker)
        return
    from mirascene.assets import AssetLibrary
    from mirascene.data.config import data_preset
    from mirascene.data.generate import generate

    with tempfile.TemporaryDirectory() as tmp:
        data = os.fspath(Path(tmp) / "objects")
        library = AssetLibrary(sources=("procedural",))
        generate(
            "objects",
            data,
            ARGS.samples,
            data_preset("tiny"),
            library,
            seed=ARGS.seed,
            progress=False,
        )
        passes = [
            [
                measure(data, Path(tmp), s, setup, rep)
                for s in ARGS.stages
                for setup in SETUPS
                if (s, setup[0]) not in SKIP
            ]
            for rep in range(ARGS.repeats)
        ]
    rows = []
    for runs in zip(*passes):  # one set-up: its best pass, every pass's rate kept
        best = dict(max(runs, key=lambda r: r["samples_per_s"]))
        best["samples_per_s_passes"] = [r["samples_per_s"] for r in runs]
        rows.append(best)
    compare(rows)
    result = {
        "machine": common.machine(ARGS.threads, torch=torch.__version__),
        "steps": ARGS.steps,
        "samples": ARGS.samples,
        "repeats": ARGS.repeats,
        "tiny_cpu": rows,
    }
    common.write_json(ARGS.out, result)
    print(
        markdown_table(
            rows,
            [
                ("stage", "stage", "{}"),
                ("loop", "loop", "{}"),
                ("processes", "processes", "{}"),
                ("threads_per_process", "threads / process", "{}"),
                ("batch_per_process", "batch / process", "{}"),
                ("samples_per_s", "samples / s", "{:.1f}"),
                ("speedup", "x best old", "{:.2f}"),
                ("loss_delta", "loss delta vs old", "{}"),
                ("wall_s", "wall s (with preload)", "{:.1f}"),
            ],
        )
    )


if __name__ == "__main__":
    main()
