"""Training speed of ``tiny`` on CPU: samples per second, one and two processes.

Generates ``--samples`` object views with the data engine (``tiny`` sizes, procedural assets,
seed ``--seed``), then runs ``--steps`` steps of each stage (``vae`` and ``pretrain`` with the
CCM layout) as one plain process and as two processes under ``torch.distributed.run`` (gloo,
DistributedDataParallel), batch ``--batch`` per process. Samples per second count every process
(global batch / step time) and come from the run's ``metrics.jsonl``, the first log interval
(warm-up) left out. Validation is not timed (it runs once, at the end).

Writes ``benchmarks/results/train.json`` and prints a Markdown table.

    python benchmarks/train.py [--steps 12] [--batch 4] [--samples 16] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import sys

import common


def parse_args(argv=None) -> argparse.Namespace:
    p = common.parser(__doc__, "train")
    p.add_argument("--steps", type=int, default=12, help="steps per run (a third is warm-up)")
    p.add_argument("--batch", type=int, default=4, help="samples per step and process")
    p.add_argument("--samples", type=int, default=16, help="generated training samples")
    p.add_argument("--worker", nargs=3, metavar=("DATA", "RUN", "STAGE"), help=argparse.SUPPRESS)
    return p.parse_args(argv)


ARGS = parse_args()
common.pin_threads(ARGS.threads)

import dataclasses
import subprocess
import tempfile
from pathlib import Path

import torch

from mirascene.report import markdown_table
from mirascene.train.metrics import read_metrics

STAGES = ("vae", "pretrain")
PROCESSES = (1, 2)


def worker(data: str, run: str, stage: str) -> None:
    """One training process (of a plain run or of torchrun's)."""
    from mirascene.model import tiny
    from mirascene.train import train_preset
    from mirascene.train.loop import DataSpec, train

    torch.set_num_threads(ARGS.threads)
    cfg = dataclasses.replace(
        train_preset("tiny", stage, "ccm"),
        steps=ARGS.steps,
        batch_size=ARGS.batch,
        log_every=max(ARGS.steps // 3, 1),
        val_every=0,
        val_samples=1,
        val_sampling_steps=1,
        checkpoint_every=ARGS.steps,
        seed=ARGS.seed,
    )
    train(cfg, tiny("ccm"), DataSpec(data), run, progress=False)


def measure(data: str, root: Path, stage: str, processes: int) -> dict:
    run = root / f"{stage}-{processes}"
    me = [os.path.abspath(__file__), "--threads", str(ARGS.threads), "--seed", str(ARGS.seed)]
    me += ["--steps", str(ARGS.steps), "--batch", str(ARGS.batch)]
    me += ["--worker", data, os.fspath(run), stage]
    cmd = [sys.executable, *me]
    if processes > 1:
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
        cmd += ["--nproc_per_node", str(processes), *me]
    subprocess.run(cmd, check=True, env={**os.environ, "OMP_NUM_THREADS": str(ARGS.threads)})
    rates = [r["samples_per_s"] for r in read_metrics(run) if "samples_per_s" in r][1:]
    return {
        "stage": stage,
        "processes": processes,
        "batch_per_process": ARGS.batch,
        "threads_per_process": ARGS.threads,
        "samples_per_s": sum(rates) / len(rates),
    }


def main() -> None:
    if ARGS.worker:
        worker(*ARGS.worker)
        return
    from mirascene.assets import AssetLibrary
    from mirascene.config import data_preset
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
        rows = [measure(data, Path(tmp), s, n) for s in STAGES for n in PROCESSES]
    result = {
        "machine": common.machine(ARGS.threads, torch=torch.__version__),
        "steps": ARGS.steps,
        "samples": ARGS.samples,
        "tiny_cpu": rows,
    }
    common.write_json(ARGS.out, result)
    print(
        markdown_table(
            rows,
            [
                ("stage", "stage", "{}"),
                ("processes", "processes", "{}"),
                ("batch_per_process", "batch / process", "{}"),
                ("samples_per_s", "samples / s", "{:.1f}"),
            ],
        )
    )


if __name__ == "__main__":
    main()
