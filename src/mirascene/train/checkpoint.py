"""Run directories: everything a resumed run needs to continue exactly.

::

    RUN/config.json        {"class", "config_class", "config": model config, "train": TrainConfig}
    RUN/model.safetensors  weights of the trained model (the VAE for stage vae)
    RUN/ema.safetensors    EMA weights (only with ema_decay > 0)
    RUN/vae/               pretrain / finetune: the frozen VAE (config.json + model.safetensors)
    RUN/state.pt           optimizer, scheduler, step, data position, RNG states

A run directory is a model folder (:mod:`mirascene.model.checkpoint`, the one reader of
``config.json``, the weights and ``vae/``) with the training state beside it, so
``CoGenModel.from_pretrained(RUN)`` (or ``SparseStructureVAE.from_pretrained(RUN)``) loads a run
as it is. This module adds only what is training's own: the run state, resuming and writing
runs. Weights are safetensors; ``state.pt`` holds only tensors, numbers, strings, lists, tuples
and dicts and is read with ``torch.load(weights_only=True)``. Every file is written to a
temporary name and renamed; ``state.pt`` is written last and both it and the weights record the
step, so a checkpoint interrupted half-way is detected, not silently mixed.

The model-folder names (``CONFIG``, ``WEIGHTS``, ``VAE_DIR``, :func:`load_weights`,
:func:`load_model_weights`, ...) stay importable from here.
"""

from __future__ import annotations

import io
import os
import random
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mirascene.formats.atomic import write_bytes_atomic
from mirascene.model.checkpoint import CONFIG_NAME as CONFIG
from mirascene.model.checkpoint import (
    VAE_DIR,
    folder_metadata,
    load_config,
    load_model_weights,
    load_weights,
    read_config,
    require_file,
    save_pretrained,
    save_weights,
)
from mirascene.model.checkpoint import WEIGHTS_NAME as WEIGHTS
from mirascene.model.config import config_from_dict, config_to_dict
from mirascene.train.config import TrainConfig

EMA = "ema.safetensors"
STATE = "state.pt"


@dataclass(frozen=True)
class TrainingState:
    """Where a run stands, besides its weights."""

    step: int
    """Optimizer steps taken."""
    epoch: int
    """Current pass over the (per-process) data order."""
    position: int
    """Samples of the current epoch already consumed by each process."""
    optimizer: dict
    """``optimizer.state_dict()``."""
    scheduler: dict
    """``scheduler.state_dict()``."""
    rng: dict
    """Global RNG states of torch (CPU and CUDA), numpy and python (:func:`rng_state`)."""


def rng_state() -> dict:
    """The global RNG states of torch, numpy and python as weights-only-loadable values."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    state = {
        "torch": torch.get_rng_state(),
        "numpy": [kind, torch.from_numpy(keys.astype(np.int64)), pos, has_gauss, gauss],
        "python": random.getstate(),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict) -> None:
    """Restore :func:`rng_state` output."""
    torch.set_rng_state(state["torch"])
    kind, keys, pos, has_gauss, gauss = state["numpy"]
    np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
    version, internal, gauss_next = state["python"]
    random.setstate((version, tuple(internal), gauss_next))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_run(
    directory: str | os.PathLike,
    model: torch.nn.Module,
    model_config: object,
    train_config: TrainConfig,
    state: TrainingState,
    ema: dict[str, torch.Tensor] | None = None,
    vae: torch.nn.Module | None = None,
) -> None:
    """Write the run directory (see the module docstring); call on rank 0 only."""
    path = Path(directory)
    step = state.step
    train = {"train": config_to_dict(train_config)}
    save_pretrained(model, model_config, path, step=step, extra=train)
    if vae is not None and not (path / VAE_DIR / WEIGHTS).exists():
        vae.save_pretrained(path / VAE_DIR)
    if ema is not None:
        save_weights(path / EMA, ema, {**folder_metadata(model, model_config), "step": step})
    buffer = io.BytesIO()
    torch.save(
        {
            "step": state.step,
            "epoch": state.epoch,
            "position": state.position,
            "optimizer": state.optimizer,
            "scheduler": state.scheduler,
            "rng": state.rng,
        },
        buffer,
    )
    write_bytes_atomic(path / STATE, buffer.getvalue())


def read_run_config(directory: str | os.PathLike, train: bool = False) -> dict:
    """The parsed ``config.json`` of a run or model folder (keys ``class``, ``config_class``,
    ``config``; ``train`` too when asked for)."""
    return read_config(directory, ("train",) if train else ())


def train_config_of(directory: str | os.PathLike) -> TrainConfig:
    """The :class:`TrainConfig` a run was started with."""
    return config_from_dict(TrainConfig, read_run_config(directory, train=True)["train"])


def model_config_of(directory: str | os.PathLike, config_class: type):
    """The model config (``config_class``) a run holds
    (:func:`mirascene.model.checkpoint.load_config`)."""
    return load_config(config_class, directory)


def load_state(directory: str | os.PathLike) -> TrainingState:
    """The :class:`TrainingState` of a run (``torch.load(weights_only=True)``)."""
    path = require_file(Path(directory) / STATE)
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
        return TrainingState(
            int(raw["step"]),
            int(raw["epoch"]),
            int(raw["position"]),
            raw["optimizer"],
            raw["scheduler"],
            raw["rng"],
        )
    except (KeyError, TypeError, EOFError, RuntimeError, ValueError, OSError) as err:
        raise ValueError(f"checkpoint file {path} is corrupted: {err}") from None
    except Exception as err:  # pickle.UnpicklingError and friends from a damaged file
        raise ValueError(f"checkpoint file {path} is corrupted: {err}") from None


def load_run(
    directory: str | os.PathLike, model: torch.nn.Module, ema: dict[str, torch.Tensor] | None
) -> TrainingState:
    """Load a run's weights into ``model`` (and ``ema``, in place) and return its state; the
    weights and the state must come from the same step."""
    path = Path(directory)
    state = load_state(path)
    step = load_model_weights(model, path / WEIGHTS)
    if step != state.step:
        raise ValueError(
            f"checkpoint file {path / WEIGHTS} is from step {step} but {path / STATE} from step "
            f"{state.step} (an interrupted save?)"
        )
    if ema is not None:
        tensors, meta = load_weights(path / EMA)
        if set(tensors) != set(ema):
            raise ValueError(f"checkpoint file {path / EMA} does not fit the model")
        if meta.get("step") != str(state.step):
            raise ValueError(f"checkpoint file {path / EMA} is not from step {state.step}")
        for k, v in tensors.items():
            ema[k].copy_(v)
    return state


__all__ = [
    "CONFIG",
    "EMA",
    "STATE",
    "VAE_DIR",
    "WEIGHTS",
    "TrainingState",
    "load_model_weights",
    "load_run",
    "load_state",
    "load_weights",
    "model_config_of",
    "read_run_config",
    "rng_state",
    "save_run",
    "set_rng_state",
    "train_config_of",
]
