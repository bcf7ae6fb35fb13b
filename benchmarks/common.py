"""Shared benchmark plumbing: arguments every benchmark takes, thread pinning before NumPy
loads, machine facts and the atomic JSON write of results."""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")


def parser(doc: str, name: str) -> argparse.ArgumentParser:
    """An argument parser with ``--threads``, ``--seed`` and ``--out`` (default
    ``benchmarks/results/NAME.json``)."""
    p = argparse.ArgumentParser(description=doc.split("\n")[0])
    p.add_argument("--threads", type=int, default=1, help="BLAS / OpenMP threads (all sides)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=os.path.join(RESULTS, f"{name}.json"))
    return p


def pin_threads(threads: int) -> None:
    """Set the thread count of every BLAS / OpenMP runtime; call before NumPy is imported."""
    if "numpy" in sys.modules:
        raise RuntimeError("pin_threads must run before numpy is imported")
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(threads)


def machine(threads: int, **extra: str) -> dict:
    import numpy as np

    return {
        "python": platform.python_version(),
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "threads": threads,
        "numpy": np.__version__,
        **extra,
    }


def write_json(path: str, result: dict) -> None:
    from mirascene.io import write_text_atomic

    write_text_atomic(path, json.dumps(result, indent=2, default=float))
