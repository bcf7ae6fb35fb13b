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
    from mirascene.formats.atomic import write_text_atomic

    write_text_atomic(path, json.dumps(result, indent=2, default=float))


def synthetic_batch(cfg, b: int, seed: int, device, image_size: int) -> dict:
    """Random tensors with the keys, shapes and dtypes of a collated ``SampleDataset`` batch
    of model config ``cfg`` (as ``tests/model/conftest.make_batch``); full views are
    ``image_size`` square. Imports torch when called, after :func:`pin_threads`."""
    import torch
    import torch.nn.functional as F

    g = torch.Generator(device).manual_seed(seed)
    h, r = image_size, cfg.layout.ccm_resolution
    n, cube = cfg.vae.resolution, cfg.layout.coord_cube_resolution

    def rand(*shape):
        return torch.rand(shape, generator=g, device=device)

    def randn(*shape):
        return torch.randn(shape, generator=g, device=device)

    q = F.normalize(randn(b, 4), dim=1)
    q = q * torch.where(q[:, :1] < 0, -1.0, 1.0)
    return {
        "image": rand(b, 3, h, h),
        "mask": (rand(b, 1, h, h) > 0.5).float(),
        "crop_image": rand(b, 3, r, r),
        "crop_mask": (rand(b, 1, r, r) > 0.5).float(),
        "ccm": rand(b, 3, r, r) - 0.5,
        "ccm_valid": rand(b, 1, r, r) > 0.4,
        "crop_pcm": randn(b, 3, r, r),
        "occupancy": (rand(b, 1, n, n, n) > 0.9).float(),
        "raw_pose": torch.cat([rand(b, 1) + 0.5, q, randn(b, 3)], dim=1),
        "coord_cube": randn(b, cube**3, 3),
    }
