"""Two processes under torchrun (gloo, CPU) train a few steps and hold identical weights."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from mirascene.train.checkpoint import WEIGHTS
from mirascene.train.metrics import read_metrics

WORKER = Path(__file__).with_name("ddp_worker.py")


def _torchrun(data: str, out: Path, stage: str, *mode: str) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]
    cmd += [os.fspath(WORKER), data, os.fspath(out), stage, *mode]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


@pytest.mark.parametrize("stage", ["pretrain", "vae"])
def test_two_processes_hold_identical_weights(tmp_path, data_dir, stage):
    _torchrun(data_dir, tmp_path, stage)
    ranks = [load_file(os.fspath(tmp_path / f"rank{r}.safetensors")) for r in (0, 1)]
    saved = load_file(os.fspath(tmp_path / "run" / WEIGHTS))
    for k in ranks[0]:
        assert torch.equal(ranks[0][k], ranks[1][k]), k
        assert torch.equal(ranks[0][k], saved[k]), k
    records = [r for r in read_metrics(tmp_path / "run") if "loss" in r]
    assert [r["step"] for r in records] == [1, 2, 3]  # rank 0 alone writes the log


def test_two_processes_resume_exactly(tmp_path, data_dir):
    """Stopped after step 1 and resumed under torchrun: the weights of the uninterrupted run."""
    _torchrun(data_dir, tmp_path / "whole", "pretrain")
    _torchrun(data_dir, tmp_path / "split", "pretrain", "stop", "1")
    _torchrun(data_dir, tmp_path / "split", "pretrain", "resume")
    a = load_file(os.fspath(tmp_path / "whole" / "run" / WEIGHTS))
    b = load_file(os.fspath(tmp_path / "split" / "run" / WEIGHTS))
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=1e-6, rtol=0, msg=k)
