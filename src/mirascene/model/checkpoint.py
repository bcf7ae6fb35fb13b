"""Model folders, the one reader and writer of them::

    DIR/config.json        {"class", "config_class", "config": the config dataclass, ...}
    DIR/model.safetensors  the state dict (metadata: class, config_class, and the step of a run)
    DIR/vae/               in a checkpoint: the sparse-structure VAE, itself a model folder
    DIR/checksums.json     optional (the shipped checkpoint has it): SHA-256 of the files above

``from_pretrained`` / ``save_pretrained`` of the models, inference
(:func:`mirascene.reconstruction.predict.load_checkpoint`) and training
(:mod:`mirascene.train.checkpoint`,
whose run folders are model folders with the training state beside them) all go through this
module. Only safetensors is read or written here; nothing is unpickled. A folder that is
missing a file, holds a damaged one (a SHA-256 that differs from ``checksums.json``, NaN or
inf weights, a config field of the wrong type) or does not fit the model is a ``ValueError``
naming the file.
"""

from __future__ import annotations

import hashlib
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

CHECKSUMS_NAME = "checksums.json"
"""At a checkpoint's root (the shipped one has it): ``{"algorithm": "sha256", "files":
{relative path: hex digest}}`` of the files a model is built from, checked before they are read
(:func:`verify_checksums`)."""
CHECKED_FILES = (CONFIG_NAME, WEIGHTS_NAME, f"{VAE_DIR}/{CONFIG_NAME}", f"{VAE_DIR}/{WEIGHTS_NAME}")
"""The files of a checkpoint that :func:`write_checksums` records (and a required
``checksums.json`` must list)."""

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
        if not isinstance(body, dict):
            raise TypeError(f"expected a JSON object, got {type(body).__name__}")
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
    try:
        return config_from_dict(config_class, body["config"], "config")
    except ValueError as err:  # names the field: "config.transformer.width: expected ..."
        raise ValueError(f"checkpoint file {Path(directory) / CONFIG_NAME}: {err}") from None


def load_weights(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Tensors and metadata of a safetensors file (on the CPU)."""
    path = require_file(Path(path))
    try:
        tensors = load_file(os.fspath(path))
        with safe_open(os.fspath(path), "pt") as f:
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise ValueError(f"checkpoint file {path} is corrupted: {err}") from None
    for name, t in tensors.items():
        if t.is_floating_point() and not bool(torch.isfinite(t).all()):
            bad = int((~torch.isfinite(t)).sum())
            raise ValueError(
                f"checkpoint file {path}: tensor {name!r} holds {bad} non-finite values "
                "(NaN or inf); the weights are damaged"
            )
    return tensors, meta


def sha256_file(path: str | os.PathLike) -> str:
    """The SHA-256 (hex) of a whole file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def write_checksums(
    directory: str | os.PathLike, names: tuple[str, ...] = CHECKED_FILES
) -> dict[str, str]:
    """Record the SHA-256 of ``names`` (paths relative to ``directory``) in
    ``directory/checksums.json``; returns them."""
    root = Path(directory)
    files = {name: sha256_file(require_file(root / name)) for name in names}
    body = {"algorithm": "sha256", "files": files}
    write_text_atomic(root / CHECKSUMS_NAME, json.dumps(body, indent=1) + "\n")
    return files


def verify_checksums(directory: str | os.PathLike, required: bool = False) -> dict[str, str] | None:
    """Check the files ``directory/checksums.json`` lists against their recorded SHA-256;
    returns the digests (None: no such file and not ``required``).

    Raises:
        ValueError: naming the file, when ``checksums.json`` is missing (``required``) or
            malformed, leaves out one of :data:`CHECKED_FILES` (``required``), names a path
            outside the folder, or a listed file is missing or differs (damaged, replaced).
    """
    root = Path(directory)
    path = root / CHECKSUMS_NAME
    if not path.is_file():
        if required:
            raise ValueError(f"checkpoint file {path} is missing (the SHA-256 of the weights)")
        return None
    try:
        body = json.loads(path.read_text(encoding="utf-8"))
        files = body["files"]
        if body.get("algorithm") != "sha256" or not isinstance(files, dict):
            raise ValueError("expected {'algorithm': 'sha256', 'files': {...}}")
        if not all(isinstance(v, str) and len(v) == 64 for v in files.values()):
            raise ValueError("a digest is not 64 hex digits")
    except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError) as err:
        raise ValueError(f"checkpoint file {path} is corrupted: {err}") from None
    missing = [n for n in CHECKED_FILES if n not in files and (required or (root / n).is_file())]
    if missing:
        raise ValueError(f"checkpoint file {path} lists no SHA-256 of {', '.join(missing)}")
    for rel, want in sorted(files.items()):
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            raise ValueError(f"checkpoint file {path} names {rel!r}, outside {root}")
        got = sha256_file(require_file(root / rel))
        if got != want.lower():
            raise ValueError(
                f"checkpoint file {root / rel} is damaged or was replaced: its SHA-256 "
                f"{got[:16]}... differs from {want[:16]}... recorded in {path}"
            )
    return dict(files)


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
    "CHECKED_FILES",
    "CHECKSUMS_NAME",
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
    "sha256_file",
    "verify_checksums",
    "write_checksums",
]
