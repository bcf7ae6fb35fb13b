"""Run directories: everything a resumed run needs to continue exactly.

::

    RUN/config.json        {"class", "config_class", "config": model config, "train": TrainConfig}
    RUN/model.safetensors  weights of the trained model (the VAE for stage vae)
    RUN/ema.safetensors    EMA weights (only with ema_decay > 0)
    RUN/vae/               pretrain / finetune: the frozen VAE (config.json + model.safetensors)
    RUN/state.pt           optimizer, scheduler, step, data position, RNG states

``config.json`` has the layout of :func:`mirascene.model.checkpoint.save_pretrained`, so
``CoGenModel.from_pretrained(RUN)`` (or ``SparseStructureVAE.from_pretrained(RUN)``) loads a run
as it is. Weights are safetensors; ``state.pt`` holds only tensors, numbers, strings, lists,
tuples and dicts and is read with ``torch.load(weights_only=True)``. Every file is written to a
temporary name and renamed; ``state.pt`` is written last and both it and the weights record the
step, so a checkpoint interrupted half-way is detected, not silently mixed.
"""

from __future__ import annotations

import io
import json
import os
import random
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from mirascene.io import write_bytes_atomic, write_text_atomic
from mirascene.model.config import config_from_dict, config_to_dict
from mirascene.train.config import TrainConfig

CONFIG = "config.json"
WEIGHTS = "model.safetensors"
EMA = "ema.safetensors"
STATE = "state.pt"
VAE_DIR = "vae"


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


def _save_weights(path: Path, state: dict, meta: dict) -> None:
    tensors = {k: v.detach().contiguous().cpu() for k, v in state.items()}
    tmp = path.with_name(f".{path.name}.tmp")
    save_file(tensors, os.fspath(tmp), metadata={k: str(v) for k, v in meta.items()})
    os.replace(tmp, path)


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
    path.mkdir(parents=True, exist_ok=True)
    meta = {"class": type(model).__name__, "config_class": type(model_config).__name__}
    body = {**meta, "config": config_to_dict(model_config), "train": config_to_dict(train_config)}
    write_text_atomic(path / CONFIG, json.dumps(body, indent=2) + "\n")
    if vae is not None and not (path / VAE_DIR / WEIGHTS).exists():
        vae.save_pretrained(path / VAE_DIR)
    step = {"step": state.step}
    _save_weights(path / WEIGHTS, model.state_dict(), {**meta, **step})
    if ema is not None:
        _save_weights(path / EMA, ema, {**meta, **step})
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


def _require_file(path: Path) -> Path:
    if not path.is_file():
        raise ValueError(f"checkpoint file {path} is missing")
    return path


def read_run_config(directory: str | os.PathLike, train: bool = False) -> dict:
    """The parsed ``config.json`` of a run or model folder (keys ``class``, ``config_class``,
    ``config``; ``train`` too when asked for)."""
    path = _require_file(Path(directory) / CONFIG)
    try:
        body = json.loads(path.read_text())
        missing = [
            k
            for k in ("class", "config_class", "config", *(("train",) if train else ()))
            if k not in body
        ]
        if missing:
            raise KeyError(", ".join(missing))
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as err:
        raise ValueError(f"checkpoint file {path} is corrupted: {err!r}") from None
    return body


def train_config_of(directory: str | os.PathLike) -> TrainConfig:
    """The :class:`TrainConfig` a run was started with."""
    return config_from_dict(TrainConfig, read_run_config(directory, train=True)["train"])


def model_config_of(directory: str | os.PathLike, config_class: type):
    """The model config (``config_class``) a run holds."""
    body = read_run_config(directory)
    if body.get("config_class") != config_class.__name__:
        raise ValueError(
            f"{directory} holds a {body.get('config_class')!r} config, not {config_class.__name__}"
        )
    return config_from_dict(config_class, body["config"])


def load_weights(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Tensors and metadata of a safetensors file; a missing or unreadable file is a
    ValueError naming it."""
    path = _require_file(Path(path))
    try:
        tensors = load_file(os.fspath(path))
        with safe_open(os.fspath(path), "pt") as f:
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise ValueError(f"checkpoint file {path} is corrupted: {err}") from None
    return tensors, meta


def load_model_weights(module: torch.nn.Module, path: str | os.PathLike) -> int | None:
    """Load ``path`` into ``module`` strictly; returns the step recorded in it (or ``None``)."""
    tensors, meta = load_weights(path)
    try:
        module.load_state_dict(tensors, strict=True)
    except RuntimeError as err:
        raise ValueError(f"checkpoint file {path} does not fit the model: {err}") from None
    return int(meta["step"]) if "step" in meta else None


def load_state(directory: str | os.PathLike) -> TrainingState:
    """The :class:`TrainingState` of a run (``torch.load(weights_only=True)``)."""
    path = _require_file(Path(directory) / STATE)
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
