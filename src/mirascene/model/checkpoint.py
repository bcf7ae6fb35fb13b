"""Model folders: ``config.json`` (the config dataclass) + ``model.safetensors`` (the state
dict). Only safetensors is read or written; nothing is unpickled."""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from mirascene.io import write_text_atomic
from mirascene.model.config import config_from_dict, config_to_dict

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"


def save_pretrained(module: torch.nn.Module, config: object, directory: str | os.PathLike) -> None:
    """Write ``module``'s persistent state and ``config`` to ``directory`` (created)."""
    path = Path(directory)
    path.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().cpu() for k, v in module.state_dict().items()}
    meta = {"class": type(module).__name__, "config_class": type(config).__name__}
    tmp = path / f".{WEIGHTS_NAME}.tmp"
    save_file(state, os.fspath(tmp), metadata=meta)
    os.replace(tmp, path / WEIGHTS_NAME)
    body = {**meta, "config": config_to_dict(config)}
    write_text_atomic(path / CONFIG_NAME, json.dumps(body, indent=2) + "\n")


def load_config(config_class: type, directory: str | os.PathLike):
    """The ``config_class`` instance saved in ``directory/config.json``."""
    body = json.loads((Path(directory) / CONFIG_NAME).read_text())
    if body.get("config_class") != config_class.__name__:
        raise ValueError(
            f"{directory} holds a {body.get('config_class')!r} config, not {config_class.__name__}"
        )
    return config_from_dict(config_class, body["config"])


def load_pretrained(cls: type, config_class: type, directory: str | os.PathLike):
    """Build ``cls(config)`` from ``directory`` and load its weights strictly (CPU)."""
    body = json.loads((Path(directory) / CONFIG_NAME).read_text())
    if body.get("class") != cls.__name__:
        raise ValueError(f"{directory} holds a {body.get('class')!r}, not a {cls.__name__}")
    model = cls(load_config(config_class, directory))
    model.load_state_dict(load_file(os.fspath(Path(directory) / WEIGHTS_NAME)), strict=True)
    return model


__all__ = ["CONFIG_NAME", "WEIGHTS_NAME", "load_config", "load_pretrained", "save_pretrained"]
