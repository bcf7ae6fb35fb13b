"""Model folders, the one reader and writer of them::

    DIR/config.json        {"class", "config_class", "config": the config dataclass, ...}
    DIR/model.safetensors  the state dict (metadata: class, config_class, and the step of a run)
    DIR/vae/               in a checkpoint: the sparse-structure VAE, itself a model folder

``from_pretrained`` / ``save_pretrained`` of the models, inference
(:func:`mirascene.reconstruction.predict.load_checkpoint`) and training
(:mod:`mirascene.train.checkpoint`,
whose run folders are model folders with the training state beside them) all go through this
module. Only safetensors is read or written here; nothing is unpickled. A folder that is
missing a file, holds a damaged one or does not fit the model is a ``ValueError`` naming the
file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from mirascene.formats.atomic import write_text_atomic
from mirascene.model.config import config_from_dict, config_to_dict

CONFIG_NAME = "config.json"
"""The config file of a model folder."""
WEIGHTS_NAME = "model.safetensors"
"""The weights file of a model folder."""
VAE_DIR = "vae"
"""The subfolder of a checkpoint that holds its sparse-structure VAE."""

_REQUIRED_KEYS = ("class", "config_class", "config")


def save_weights(path: str | os.PathLike, tensors: dict, metadata: dict) -> None:
    """Write ``tensors`` (detached, contiguous, on the CPU) and ``metadata`` (as strings) to the
    safetensors file ``path`` through a temporary name and a rename."""
    path = Path(path)
    state = {k: v.detach().contiguous().cpu() for k, v in tensors.items()}
    tmp = path.with_name(f".{path.name}.tmp")
    save_file(state, os.fspath(tmp), metadata={k: str(v) for k, v in metadata.items()})
    os.replace(tmp, path)


def save_pretrained(
    module: torch.nn.Module,
    config: object,
    directory: str | os.PathLike,
    *,
    step: int | None = None,
    extra: dict | None = None,
) -> None:
    """Write ``module``'s persistent state and ``config`` to ``directory`` (created).

    ``step`` is recorded in the weights' metadata and ``extra`` (JSON values) is merged into
    ``config.json``; training uses both for its run folders."""
    path = Path(directory)
    path.mkdir(parents=True, exist_ok=True)
    meta = folder_metadata(module, config)
    step_meta = {} if step is None else {"step": step}
    save_weights(path / WEIGHTS_NAME, module.state_dict(), {**meta, **step_meta})
    body = {**meta, "config": config_to_dict(config), **(extra or {})}
    write_text_atomic(path / CONFIG_NAME, json.dumps(body, indent=2) + "\n")


def folder_metadata(module: torch.nn.Module, config: object) -> dict[str, str]:
    """The ``class`` and ``config_class`` entries a model folder records for ``module``."""
    return {"class": type(module).__name__, "config_class": type(config).__name__}


def require_file(path: Path) -> Path:
    """``path``, or a ``ValueError`` saying that this checkpoint file is missing."""
    if not path.is_file():
        raise ValueError(f"checkpoint file {path} is missing")
    return path


def read_config(directory: str | os.PathLike, required: tuple[str, ...] = ()) -> dict:
    """The parsed ``config.json`` of a model folder; it must hold ``class``, ``config_class``,
    ``config`` and the keys in ``required``."""
    path = require_file(Path(directory) / CONFIG_NAME)
    try:
        body = json.loads(path.read_text())
        missing = [k for k in (*_REQUIRED_KEYS, *required) if k not in body]
        if missing:
            raise KeyError(", ".join(missing))
    except (json.JSONDecodeError, KeyError, TypeError, UnicodeDecodeError) as err:
        raise ValueError(f"checkpoint file {path} is corrupted: {err!r}") from None
    return body


def load_config(config_class: type, directory: str | os.PathLike):
    """The ``config_class`` instance saved in ``directory/config.json``."""
    return _config_of(read_config(directory), config_class, directory)


def _config_of(body: dict, config_class: type, directory: str | os.PathLike):
    if body["config_class"] != config_class.__name__:
        raise ValueError(
            f"{directory} holds a {body['config_class']!r} config, not {config_class.__name__}"
        )
    return config_from_dict(config_class, body["config"])


def load_weights(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Tensors and metadata of a safetensors file (on the CPU)."""
    path = require_file(Path(path))
    try:
        tensors = load_file(os.fspath(path))
        with safe_open(os.fspath(path), "pt") as f:
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise ValueError(f"checkpoint file {path} is corrupted: {err}") from None
    return tensors, meta


def load_model_weights(module: torch.nn.Module, path: str | os.PathLike) -> int | None:
    """Load the safetensors file ``path`` into ``module`` strictly; returns the step recorded
    in it (``None`` for a folder written outside a training run)."""
    tensors, meta = load_weights(path)
    try:
        module.load_state_dict(tensors, strict=True)
    except RuntimeError as err:
        raise ValueError(f"checkpoint file {path} does not fit the model: {err}") from None
    return int(meta["step"]) if "step" in meta else None


def load_pretrained(cls: type, config_class: type, directory: str | os.PathLike):
    """Build ``cls(config)`` from the model folder ``directory`` and load its weights strictly
    (on the CPU)."""
    body = read_config(directory)
    if body["class"] != cls.__name__:
        raise ValueError(f"{directory} holds a {body['class']!r}, not a {cls.__name__}")
    model = cls(_config_of(body, config_class, directory))
    load_model_weights(model, Path(directory) / WEIGHTS_NAME)
    return model


__all__ = [
    "CONFIG_NAME",
    "VAE_DIR",
    "WEIGHTS_NAME",
    "folder_metadata",
    "load_config",
    "load_model_weights",
    "load_pretrained",
    "load_weights",
    "read_config",
    "require_file",
    "save_pretrained",
    "save_weights",
]
