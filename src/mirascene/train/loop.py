"""The training loop, one function read top to bottom (:func:`train`).

    world -> data (seeded, sharded, resumable order) -> model (+ frozen VAE) -> DDP ->
    [preload: samples in memory, latents encoded once] ->
    AdamW over trainable parameters -> linear LR schedule -> optional EMA -> resume ->
    per step: forward (vae_loss | flow_loss), backward, clip, step, schedule, EMA ->
    log (tqdm, metrics.jsonl, TensorBoard) / validate / checkpoint (rank 0)

Run it as a plain process or under ``torchrun`` (DistributedDataParallel, gloo on CPU, NCCL on
CUDA). Every noise draw of step ``k`` on rank ``r`` comes from a generator seeded by
``(seed, r, k)``, and the data order by ``(seed, epoch)``, so a run stopped at step ``k`` and
resumed ends with the weights of an uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import default_collate
from tqdm import tqdm

from mirascene.data.dataset import SampleDataset
from mirascene.model.config import ModelConfig
from mirascene.model.flow import flow_loss
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE, vae_loss
from mirascene.train import checkpoint as ckpt
from mirascene.train.config import TrainConfig
from mirascene.train.data import build_loader, check_sizes
from mirascene.train.distributed import barrier, close_world, init_world, mean_over_world
from mirascene.train.ema import ema_decay_at, update_ema
from mirascene.train.metrics import MetricsLog
from mirascene.train.preload import Preloaded, stage_keys
from mirascene.train.validate import Validation, fit_mean_shape, validate_cogen, validate_vae


@dataclass(frozen=True)
class DataSpec:
    """Where the samples come from."""

    train: str
    """Training data directory (``mira-scene data objects|scenes``)."""
    val: str | None = None
    """Validation data directory; default: the training data."""
    families: tuple[str, ...] | None = None
    """Train only on these asset families."""
    exclude_families: tuple[str, ...] = ()
    """Hold these families out of training."""
    val_families: tuple[str, ...] | None = None
    """Validate only on these families (e.g. the held-out ones)."""


@dataclass(frozen=True)
class TrainResult:
    """What a finished (or stopped) run reports."""

    run: Path
    """The run directory."""
    step: int
    """Steps taken in all."""
    loss: float
    """Mean training loss of the last log interval (over all processes)."""
    validation: Validation | None
    """The last validation (``None`` if none ran)."""
    seconds: float
    """Wall time of this invocation."""
    model: nn.Module = field(repr=False, compare=False)
    """The trained model of this process (not wrapped in DDP)."""


class VAEObjective(nn.Module):
    """Stage ``vae``: ``vae_loss`` of the VAE on the batch's occupancies (DDP wraps this)."""

    def __init__(self, vae: SparseStructureVAE) -> None:
        super().__init__()
        self.model = vae

    def forward(self, batch: dict, latent, generator: torch.Generator) -> dict:
        loss = vae_loss(
            self.model(batch["occupancy"], generator), batch["occupancy"], self.model.config
        )
        return {"loss": loss.total, "bce": loss.bce, "dice": loss.dice, "kl": loss.kl}


class FlowObjective(nn.Module):
    """Stages ``pretrain`` / ``finetune``: ``flow_loss`` of the co-generation model."""

    def __init__(self, model: CoGenModel, flow) -> None:
        super().__init__()
        self.model, self.flow = model, flow

    def forward(self, batch: dict, latent: torch.Tensor, generator: torch.Generator) -> dict:
        loss = flow_loss(self.model, batch, latent, self.flow, generator)
        return {"loss": loss.total, "geometry": loss.geometry, "layout": loss.layout}


def step_seed(seed: int, rank: int, step: int) -> int:
    """The seed of every noise draw of ``step`` on ``rank``."""
    return int(np.random.SeedSequence([seed, rank, step]).generate_state(1, np.uint64)[0] >> 1)


def lr_factor(config: TrainConfig, step: int) -> float:
    """Multiplier of ``config.lr`` at ``step``: linear warm-up, then linear to ``final_lr``."""
    if step < config.warmup_steps:
        return (step + 1) / config.warmup_steps
    span = max(config.steps - config.warmup_steps, 1)
    frac = min((step - config.warmup_steps) / span, 1.0)
    return 1.0 + frac * (config.final_lr / config.lr - 1.0)


def _load_vae(
    source: str | None, init: str | None, resumed: Path | None, config: ModelConfig
) -> SparseStructureVAE:
    """The frozen VAE of a co-generation stage: ``source`` (a VAE folder or a ``vae`` run),
    else the ``vae/`` of the run being resumed, else that of the ``init`` run, else a fresh one
    (with a warning: geometry latents of an untrained VAE only suit smoke tests)."""
    for run in (resumed, None if init is None else Path(init)):
        if source is None and run is not None and (run / ckpt.VAE_DIR).is_dir():
            source = str(run / ckpt.VAE_DIR)
    if source is None:
        if int(os.environ.get("RANK", "0")) == 0:
            print("warning: no --vae given; using an untrained VAE", file=sys.stderr)
        vae = SparseStructureVAE(config.vae)
    else:
        vae = SparseStructureVAE(ckpt.model_config_of(source, type(config.vae)))
        ckpt.load_model_weights(vae, Path(source) / ckpt.WEIGHTS)
        if vae.config != config.vae:
            raise ValueError(f"the VAE in {source} does not match the model's VAE config")
    return vae.requires_grad_(False).eval()


def train(
    config: TrainConfig,
    model_config: ModelConfig,
    data: DataSpec,
    out: str | Path,
    *,
    resume: bool = False,
    init: str | None = None,
    vae_source: str | None = None,
    stop_at: int | None = None,
    device: str | None = None,
    progress: bool = True,
) -> TrainResult:
    """Train one stage into the run directory ``out`` (see the module docstring).

    Args:
        config: the training config (its stage picks the model and the loss).
        model_config: the model config (``model_config.vae`` alone for stage ``vae``).
        data: training and validation data.
        out: the run directory (:mod:`mirascene.train.checkpoint`).
        resume: continue the run in ``out`` from its checkpoint.
        init: a run (or model folder) whose ``ema.safetensors`` (if it kept an EMA) or else
            ``model.safetensors`` initialises the model (e.g. the pretrain run of a fine-tune);
            its ``vae/`` is the default VAE.
        vae_source: the VAE of a co-generation stage (a ``vae`` run or VAE folder).
        stop_at: stop (with a checkpoint) after this step, as an interrupted run would.
        device: ``cpu`` or ``cuda``; default CUDA when available.
        progress: show the progress bar (rank 0).
    """
    started = time.perf_counter()
    out = Path(out)
    if resume and not (out / ckpt.STATE).exists():
        raise ValueError(f"--resume: {out} holds no checkpoint ({ckpt.STATE} is missing)")
    if not resume and (out / ckpt.STATE).exists():
        raise ValueError(f"{out} already holds a run; pass --resume or choose another --out")
    if config.layout != model_config.layout.kind:
        raise ValueError(
            f"train layout {config.layout!r} != model layout {model_config.layout.kind!r}"
        )
    world = init_world(device)
    try:
        # --- seeds: initial weights are the same on every rank (DDP also broadcasts rank 0's)
        torch.manual_seed(config.seed)
        np.random.seed(config.seed % 2**32)
        random.seed(config.seed)

        # --- data: a seeded order sharded over processes; validation: a fixed batch on rank 0
        cube = model_config.layout.coord_cube_resolution
        dataset = SampleDataset(data.train, data.families, data.exclude_families, cube)
        check_sizes(dataset, model_config, data.train)
        loader, sampler = build_loader(
            dataset, world, config.batch_size, config.seed, config.num_workers
        )
        val_batch, mean_shape = None, None
        if world.main:
            val_set = SampleDataset(data.val or data.train, data.val_families, (), cube)
            check_sizes(val_set, model_config, data.val or data.train)
            n_val = min(config.val_samples, len(val_set))
            if n_val > 0:
                items = [val_set[i] for i in range(n_val)]
                val_batch = {k: v.to(world.device) for k, v in default_collate(items).items()}
                # the occupancy peer: the mean shape of (up to 256 of) the training samples
                train_occ = [dataset[i]["occupancy"] for i in range(min(len(dataset), 256))]
                mean_shape = fit_mean_shape(torch.stack(train_occ)).occupancy.to(world.device)

        # --- model: the VAE itself (stage vae) or the co-generation model over a frozen VAE
        vae = None
        if config.stage == "vae":
            model: nn.Module = SparseStructureVAE(model_config.vae)
            objective: nn.Module = VAEObjective(model)
        else:
            vae = _load_vae(vae_source, init, out if resume else None, model_config).to(
                world.device
            )
            model = CoGenModel(model_config)
            flow = dataclasses.replace(
                model_config.flow, condition_dropout=config.condition_dropout
            )
            objective = FlowObjective(model, flow)
        if init is not None and not resume:  # the init run's EMA weights when it kept them
            weights = Path(init) / ckpt.EMA
            ckpt.load_model_weights(
                model, weights if weights.is_file() else Path(init) / ckpt.WEIGHTS
            )
        model.to(world.device)
        if config.compile_blocks and vae is not None:  # training steps only; see TrainConfig
            model.transformer.compile_blocks()
        memory = None
        if config.preload:
            memory = Preloaded(
                dataset,
                stage_keys(config.stage, config.layout),
                model_config.encoder.image_size if vae is not None else None,
                vae,
                progress=progress and world.main,
                world=world,
            )
        ema = None
        if config.ema_decay > 0:
            ema = {k: v.detach().clone() for k, v in model.state_dict().items()}

        # --- resume: weights (and EMA) before DDP broadcasts them; optimizer state below
        state = ckpt.load_run(out, model, ema) if resume else None
        if world.distributed:
            ids = [world.device.index] if world.device.type == "cuda" else None
            objective = DistributedDataParallel(objective, device_ids=ids)

        # --- optimizer: AdamW over trainable parameters; matrices and kernels decay
        params = [p for p in model.parameters() if p.requires_grad]
        groups = [
            {"params": [p for p in params if p.dim() >= 2], "weight_decay": config.weight_decay},
            {"params": [p for p in params if p.dim() < 2], "weight_decay": 0.0},
        ]
        optimizer = torch.optim.AdamW(
            groups, lr=config.lr, betas=tuple(config.betas), fused=config.fused_optimizer or None
        )
        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: lr_factor(config, s))
        step, epoch, position = 0, 0, 0
        if state is not None:
            optimizer.load_state_dict(state.optimizer)
            scheduler.load_state_dict(state.scheduler)
            ckpt.set_rng_state(state.rng)
            step, epoch, position = state.step, state.epoch, state.position

        # --- logging (rank 0)
        log = MetricsLog(out, step if resume else None) if world.main else None
        bar = tqdm(
            total=config.steps, initial=step, disable=not (world.main and progress), unit="step"
        )
        cuda_bf16 = world.device.type == "cuda" and config.bf16
        generator = torch.Generator(world.device)
        stop = config.steps if stop_at is None else min(stop_at, config.steps)
        running, count, last_loss, validation = None, 0, float("nan"), None
        tick, paused = time.perf_counter(), 0.0

        def save() -> None:
            if world.main:
                ts = ckpt.TrainingState(
                    step,
                    epoch,
                    position,
                    optimizer.state_dict(),
                    scheduler.state_dict(),
                    ckpt.rng_state(),
                )
                ckpt.save_run(
                    out,
                    model,
                    model_config if vae is not None else model_config.vae,
                    config,
                    ts,
                    ema,
                    vae,
                )
            barrier(world)

        def run_validation() -> Validation | None:
            if val_batch is None:
                return None
            model.eval()  # float32 (no autocast): the sampler integrates 10s of steps
            live = None
            if ema is not None:  # validate the EMA weights, the ones a checkpoint ships
                live = {k: v.detach().clone() for k, v in model.state_dict().items()}
                model.load_state_dict(ema)
            if vae is None:
                result = validate_vae(model, val_batch, mean_shape=mean_shape)
            else:
                result = validate_cogen(
                    model,
                    vae,
                    val_batch,
                    config.val_sampling_steps,
                    config.seed,
                    mean_shape=mean_shape,
                )
            if live is not None:
                model.load_state_dict(live)
            model.train()
            return result

        # --- the loop
        model.train()
        while step < stop:
            sampler.set_epoch(epoch, position)
            if memory is None:
                batches = loader
            else:
                batches = memory.batches(iter(sampler), config.batch_size, world.device)
            for batch in batches:
                batch = {k: v.to(world.device, non_blocking=True) for k, v in batch.items()}
                generator.manual_seed(step_seed(config.seed, world.rank, step))
                with torch.autocast("cuda", torch.bfloat16, enabled=cuda_bf16):
                    latent = batch.get("latent")
                    if vae is not None and latent is None:
                        with torch.no_grad():
                            latent = vae.encode(batch["occupancy"]).mean.float()
                    losses = objective(batch, latent, generator)
                optimizer.zero_grad(set_to_none=True)
                losses["loss"].backward()
                grad_norm = None
                if config.grad_clip > 0:
                    grad_norm = torch.nn.utils.clip_grad_norm_(params, config.grad_clip)
                optimizer.step()
                scheduler.step()
                if ema is not None:
                    update_ema(ema, model.state_dict(), ema_decay_at(config, step))
                step += 1
                position += config.batch_size
                bar.update(1)
                parts = torch.stack([v.detach().float() for v in losses.values()])
                running = parts if running is None else running + parts
                count += 1

                # --- log: mean losses over the interval and the world, samples per second
                if step % config.log_every == 0 or step == stop:
                    mean = mean_over_world(running / count, world)
                    now = time.perf_counter()
                    busy = max(now - tick - paused, 1e-9)  # validation and saving left out
                    rate = count * config.batch_size * world.size / busy
                    last_loss = float(mean[0])
                    if world.main:
                        record = {"step": step, "epoch": epoch, "lr": scheduler.get_last_lr()[0]}
                        record |= {k: float(v) for k, v in zip(losses, mean)}
                        if grad_norm is not None:
                            record["grad_norm"] = float(grad_norm)
                        record["samples_per_s"] = rate
                        log.write(record)
                        bar.set_postfix(loss=f"{last_loss:.4f}", samples_s=f"{rate:.1f}")
                    running, count, tick, paused = None, 0, time.perf_counter(), 0.0

                # --- validate (rank 0) and checkpoint (rank 0)
                end, pause = step == stop, time.perf_counter()
                if world.main and ((config.val_every and step % config.val_every == 0) or end):
                    validation = run_validation()
                    if validation is not None:
                        log.write({"step": step, **validation.as_dict()})
                if step % config.checkpoint_every == 0 or end:
                    save()
                paused += time.perf_counter() - pause
                if step >= stop:
                    break
            else:
                epoch, position = epoch + 1, 0
        bar.close()
        if log is not None:
            log.close()
        return TrainResult(out, step, last_loss, validation, time.perf_counter() - started, model)
    finally:
        close_world(world)


__all__ = [
    "DataSpec",
    "FlowObjective",
    "TrainResult",
    "VAEObjective",
    "lr_factor",
    "step_seed",
    "train",
]
