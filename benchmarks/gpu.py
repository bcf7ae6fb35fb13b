"""GPU check of the ``paper`` preset: sampling speed and memory, a short torchrun training run.

On CUDA, with random weights (``paper()``: ``CoGenModel``, its DINOv2 encoder built from the
config offline, a random VAE), bf16 autocast and SDPA held to its fused kernels (flash /
memory-efficient; PyTorch's choice where they fail, recorded):

- ``sampling``: seconds per object of the predictor's path (``encode_conditions``, 30 guided
  Euler steps of ``flow.sample`` with CFG 3.0, VAE and layout decode), median of ``--repeats``
  objects after an untimed warm-up one; peak ``torch.cuda.max_memory_allocated``;
- ``training``: ``--steps`` steps of the paper pre-training config under ``torchrun`` (a process
  per GPU, NCCL and DDP even for a world of one; AdamW, clipping, condition dropout and step seeds
  of ``train.loop``) on a fixed synthetic batch per rank in the dataset's format; the losses must
  be finite and falling (last quarter's mean below the first's). ``--checkpointing auto``: a
  probe step decides whether the batch needs gradient checkpointing of the MoT blocks.

Each part writes its section of ``benchmarks/results/gpu.json`` as it ends (``--part train``
reruns the training alone); exit 1 if a check fails; about 2 minutes on one H100. Without CUDA
it prints one line and exits 0, writing nothing.

    python benchmarks/gpu.py [--quick] [--part all|sample|train] [--steps 20] [--repeats 3]
                             [--batch 4] [--gpus N] [--checkpointing auto|on|off]
"""

from __future__ import annotations

import argparse

import common


def parse_args(argv=None) -> argparse.Namespace:
    p = common.parser(__doc__, "gpu")
    p.add_argument("--quick", action="store_true", help="1 timed object and 8 training steps")
    p.add_argument("--part", choices=("all", "sample", "train"), default="all")
    p.add_argument("--repeats", type=int, help="timed objects, median reported (3; --quick: 1)")
    p.add_argument("--steps", type=int, help="training steps (20; --quick: 8)")
    p.add_argument("--batch", type=int, help="training samples per GPU (paper: 4)")
    p.add_argument("--gpus", type=int, help="torchrun processes (default: every visible GPU)")
    p.add_argument("--checkpointing", choices=("auto", "on", "off"), default="auto")
    p.add_argument("--worker", help=argparse.SUPPRESS)  # torchrun process; rank 0 writes here
    args = p.parse_args(argv)
    args.repeats = args.repeats or (1 if args.quick else 3)
    args.steps = args.steps or (8 if args.quick else 20)
    return args


ARGS = parse_args()
common.pin_threads(ARGS.threads)

import gc
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.nn.parallel import DistributedDataParallel

from mirascene.data.config import data_preset
from mirascene.model import CoGenModel, SparseStructureVAE, paper, sample
from mirascene.train import train_preset
from mirascene.train.distributed import init_world, mean_over_world
from mirascene.train.loop import FlowObjective, lr_factor, step_seed

FUSED = [SDPBackend.FLASH_ATTENTION, SDPBackend.EFFICIENT_ATTENTION]
BACKENDS = {True: FUSED, False: [*FUSED, SDPBackend.CUDNN_ATTENTION, SDPBackend.MATH]}
GIB = 2**30


def clock() -> float:
    torch.cuda.synchronize()
    return time.perf_counter()


def fused_sdpa(device: torch.device, head_dim: int) -> bool:
    """Whether the fused SDPA kernels run the model's attention (bf16), forward and backward."""
    q = torch.randn(2, 16, 256, head_dim, device=device, dtype=torch.bfloat16, requires_grad=True)
    try:
        with sdpa_kernel(FUSED):
            F.scaled_dot_product_attention(q, q, q).sum().backward()
    except RuntimeError as err:
        print(f"fused SDPA kernels unavailable, PyTorch chooses: {err}", file=sys.stderr)
        return False
    return True


def meta(fused: bool) -> dict:
    gpu = f"{torch.cuda.device_count()} x {torch.cuda.get_device_name(0)}"
    facts = {"torch": torch.__version__, "cuda": str(torch.version.cuda), "gpu": gpu}
    sdpa = "flash / memory-efficient" if fused else "default"
    machine = common.machine(ARGS.threads, **facts)
    return {"machine": machine, "quick": ARGS.quick, "layout": "ccm", "sdpa": sdpa}


def synthetic_batch(cfg, b: int, seed: int, device: torch.device) -> dict:
    """:func:`common.synthetic_batch` at the ``paper`` data preset's view size."""
    return common.synthetic_batch(cfg, b, seed, device, data_preset("paper").image_size)


def sampling(device: torch.device) -> dict:
    cfg = paper()
    torch.manual_seed(ARGS.seed)
    with torch.device(device):  # random init on the GPU; DINOv2 from its config (no download)
        model, vae = CoGenModel(cfg).eval(), SparseStructureVAE(cfg.vae).eval()
    batch = synthetic_batch(cfg, 1, ARGS.seed, device)
    weights = torch.cuda.memory_allocated(device)
    fused = fused_sdpa(device, cfg.transformer.head_dim)

    @torch.no_grad()
    def one(i: int) -> dict:
        g = torch.Generator(device).manual_seed(ARGS.seed + i)
        with sdpa_kernel(BACKENDS[fused]), torch.autocast("cuda", torch.bfloat16):
            t0 = clock()
            cond = model.encode_conditions(batch)
            t1 = clock()
            out = sample(model, cond, generator=g)  # cfg.flow: 30 Euler steps, CFG 3.0
            t2 = clock()
            vae.decode(out.geometry.float())
            layout = model.layout.decode(out.layout.float())
            t3 = clock()
        finite = bool(torch.isfinite(out.geometry).all() and torch.isfinite(layout).all())
        times = {"encode_s": t1 - t0, "sample_s": t2 - t1, "decode_s": t3 - t2, "total_s": t3 - t0}
        return {**times, "finite": finite}

    one(-1)  # warm-up: kernel selection, allocator, cuDNN autotuning; not timed
    torch.cuda.reset_peak_memory_stats(device)
    runs = [one(i) for i in range(ARGS.repeats)]
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0] if k.endswith("_s")}
    return {
        **meta(fused),
        "steps": cfg.flow.steps,
        "guidance_scale": cfg.flow.guidance_scale,
        "encoder_attention": str(model.encoder.model.config._attn_implementation),
        "objects": ARGS.repeats,
        "seconds_per_object": med["total_s"],
        **med,
        "weights_gib": weights / GIB,
        "peak_memory_gib": torch.cuda.max_memory_allocated(device) / GIB,
        "finite": all(r["finite"] for r in runs),
    }


def train_steps(world) -> dict:
    """``--steps`` steps of the paper pre-training objective in this torchrun process."""
    cfg, dev = paper(), world.device
    tc = train_preset("paper", "pretrain")
    tc = replace(tc, steps=ARGS.steps, batch_size=ARGS.batch or tc.batch_size)
    torch.manual_seed(tc.seed)  # the same initial weights on every rank, as in the loop
    with torch.device(dev):
        model = CoGenModel(cfg)
        vae = SparseStructureVAE(cfg.vae).requires_grad_(False).eval()
    batch = synthetic_batch(cfg, tc.batch_size, ARGS.seed + 1 + world.rank, dev)
    with torch.no_grad(), torch.autocast("cuda", torch.bfloat16, enabled=tc.bf16):
        latent = vae.encode(batch["occupancy"]).mean.float()
    del vae
    objective = FlowObjective(model, replace(cfg.flow, condition_dropout=tc.condition_dropout))
    params = [p for p in model.parameters() if p.requires_grad]
    fused, generator = fused_sdpa(dev, cfg.transformer.head_dim), torch.Generator(dev)
    model.train()

    def forward_backward(k: int, module) -> torch.Tensor:
        generator.manual_seed(step_seed(tc.seed, world.rank, k))
        with sdpa_kernel(BACKENDS[fused]), torch.autocast("cuda", torch.bfloat16, enabled=tc.bf16):
            loss = module(batch, latent, generator)["loss"]
        loss.backward()
        return loss

    checkpointing, probe = ARGS.checkpointing == "on", None
    if ARGS.checkpointing == "auto":  # one forward + backward, before DDP and the optimizer
        torch.cuda.reset_peak_memory_stats(dev)
        try:
            forward_backward(0, objective)
            probe = torch.cuda.max_memory_allocated(dev)
        except torch.cuda.OutOfMemoryError:
            pass
        model.zero_grad(set_to_none=True)
        gc.collect()
        torch.cuda.empty_cache()
        extra = 12 * sum(p.numel() for p in params)  # AdamW's moments, DDP's gradient buckets
        room = 0.9 * torch.cuda.get_device_properties(dev).total_memory
        need = torch.tensor(float(probe is None or probe + extra > room), device=dev)
        dist.all_reduce(need, op=dist.ReduceOp.MAX)  # every rank decides alike
        checkpointing = bool(need.item())
    model.transformer.gradient_checkpointing = checkpointing

    objective = DistributedDataParallel(objective, device_ids=[dev.index])
    decay = [p for p in params if p.dim() >= 2]
    groups = [{"params": decay, "weight_decay": tc.weight_decay}]
    groups += [{"params": [p for p in params if p.dim() < 2], "weight_decay": 0.0}]
    fused_adam = tc.fused_optimizer or None
    optimizer = torch.optim.AdamW(groups, lr=tc.lr, betas=tuple(tc.betas), fused=fused_adam)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(tc, s))
    torch.cuda.reset_peak_memory_stats(dev)
    losses, norms, times = [], [], []
    for k in range(tc.steps):
        t0 = clock()
        optimizer.zero_grad(set_to_none=True)
        loss = forward_backward(k, objective)
        norms.append(float(torch.nn.utils.clip_grad_norm_(params, tc.grad_clip)))
        optimizer.step()
        scheduler.step()
        losses.append(float(mean_over_world(loss.detach().float(), world)))
        times.append(clock() - t0)
    quarter = max(len(losses) // 4, 1)
    first, last = statistics.mean(losses[:quarter]), statistics.mean(losses[-quarter:])
    step_s = statistics.median(times[1:] or times)  # the first step allocates AdamW's state
    return {
        **meta(fused),
        "backend": dist.get_backend(),
        "processes": world.size,
        "batch_per_gpu": tc.batch_size,
        "steps": tc.steps,
        "gradient_checkpointing": checkpointing,
        "probe_peak_gib": None if probe is None else probe / GIB,
        "first_loss": losses[0],
        "last_loss": losses[-1],
        "quarter_means": [first, last],
        "finite": all(math.isfinite(v) for v in losses + norms),
        "falling": last < first,
        "step_s": step_s,
        "samples_per_s": tc.batch_size * world.size / step_s,
        "peak_memory_gib": torch.cuda.max_memory_allocated(dev) / GIB,
        "losses": losses,
        "grad_norms": norms,
    }


def train_worker(path: str) -> None:
    world = init_world("cuda")
    if not dist.is_initialized():  # a world of one: join NCCL anyway, so DDP's all-reduce runs
        dist.init_process_group(backend="nccl")
    try:
        result = train_steps(world)
        if world.main:
            with open(path, "w") as f:
                json.dump(result, f)
    finally:
        dist.destroy_process_group()


def training() -> dict:
    n = ARGS.gpus or torch.cuda.device_count()
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node"]
    cmd += [str(n), os.path.abspath(__file__), "--threads", str(ARGS.threads)]
    cmd += ["--seed", str(ARGS.seed), "--steps", str(ARGS.steps)]
    cmd += ["--checkpointing", ARGS.checkpointing] + (["--quick"] if ARGS.quick else [])
    cmd += ["--batch", str(ARGS.batch)] if ARGS.batch else []
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "train.json")
        rc = subprocess.run([*cmd, "--worker", path], check=False).returncode
        if rc != 0 or not os.path.exists(path):
            return {**meta(False), "error": f"torchrun exited with {rc}", "processes": n}
        with open(path) as f:
            result = json.load(f)
    return {**result, "wall_s": time.perf_counter() - started}


def report(name: str, result: dict, keys: tuple[str, ...]) -> None:
    shown = (f"{k} {v:.4g}" if isinstance(v := result[k], float) else f"{k} {v}" for k in keys)
    print(f"{name} ({result['sdpa']} SDPA):", ", ".join(shown))


def main() -> int:
    if ARGS.worker:
        train_worker(ARGS.worker)
        return 0
    if not torch.cuda.is_available():
        print("benchmarks/gpu.py: no CUDA device on this machine; nothing measured or written")
        return 0
    result = {}
    if os.path.exists(ARGS.out):  # keep the section a partial rerun does not replace
        with open(ARGS.out) as f:
            result = json.load(f)
    ok = True
    if ARGS.part in ("all", "sample"):
        result["sampling"] = s = sampling(torch.device("cuda", 0))
        common.write_json(ARGS.out, result)
        report("sampling", s, ("seconds_per_object", "sample_s", "peak_memory_gib", "finite"))
        ok &= s["finite"]
        torch.cuda.empty_cache()  # the sampling model is gone; its cached blocks go too
    if ARGS.part in ("all", "train"):
        result["training"] = t = training()
        common.write_json(ARGS.out, result)
        if "error" in t:
            print(f"training: {t['error']}")
            return 1
        report("training", t, ("gradient_checkpointing", "first_loss", "last_loss", "step_s"))
        report("training", t, ("peak_memory_gib", "finite", "falling"))
        ok &= t["finite"] and t["falling"]
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
