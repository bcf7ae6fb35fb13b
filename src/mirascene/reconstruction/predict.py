"""Stage ``predict`` with a trained model: :class:`ModelPredictor`.

For one object it builds the conditions the model was trained on (the full image and mask, the
object's crop, crop mask and crop point map from the scene's depth), draws one joint sample of
the geometry latent and the CCM (:func:`mirascene.model.flow.sample`, seeded per object), decodes
the latent with the sparse-structure VAE into a canonical occupancy and returns both as an
:class:`~mirascene.reconstruction.types.ObjectPrediction`. The pose is *not* predicted here: the
``align``
stage fits it to the scene's point map from the CCM.

A checkpoint is a folder as ``mira-scene train`` writes it (a ``pretrain`` or ``finetune`` run,
or a copy of one without ``state.pt``)::

    CKPT/config.json, CKPT/model.safetensors         the co-generation model
    CKPT/vae/config.json, CKPT/vae/model.safetensors the sparse-structure VAE

Weights are read with safetensors only. :data:`DEFAULT_CHECKPOINT` is the tiny CCM model that
ships with the package (``MODEL_CARD.md``).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mirascene.config import MAX_SAMPLING_STEPS, check_int_range, check_seed
from mirascene.geometry.crop import crop_image
from mirascene.geometry.types import ObjectCrop
from mirascene.model.checkpoint import CONFIG_NAME, VAE_DIR, WEIGHTS_NAME, verify_checksums
from mirascene.model.flow import sample
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE
from mirascene.reconstruction.baselines import layout_prediction
from mirascene.reconstruction.types import ObjectPrediction

DEFAULT_CHECKPOINT = Path(__file__).parents[1] / "weights" / "tiny-ccm"
"""The shipped tiny CCM checkpoint (trained by ``scripts/train_tiny.sh``)."""


@dataclass(frozen=True)
class SamplingConfig:
    """How the predictor samples (``None``: the checkpoint's ``flow`` config)."""

    steps: int | None = None
    """Euler steps of the flow sampler."""
    guidance_scale: float | None = None
    """Classifier-free guidance scale of the geometry stream."""
    layout_temperature: float | None = None
    """Scale of the layout stream's starting noise (0: deterministic CCM given the geometry
    noise; 1: the paper's sampler)."""
    seed: int = 0
    """Run seed in ``[0, 2**63 - 1]``; object ``k`` is sampled from a generator seeded with
    :func:`object_seed` ``(seed, k)``."""

    def __post_init__(self) -> None:
        check_seed(self.seed, "sampling seed")
        if self.steps is not None:
            check_int_range(self.steps, 1, MAX_SAMPLING_STEPS, "sampling steps")
        if self.layout_temperature is not None and not self.layout_temperature >= 0:
            raise ValueError(f"layout temperature must be >= 0, got {self.layout_temperature}")


SEEDING = "sha256-v1"
"""Name of the :func:`object_seed` scheme (part of the fingerprint: a new scheme is a miss)."""


def object_seed(seed: int, index: int) -> int:
    """The torch seed of object ``index`` in a run seeded ``seed``: the first 8 bytes, read as a
    big-endian unsigned 64-bit integer, of ``SHA-256("mirascene/object-seed/v1:{seed}:{index}")``
    (ASCII, decimal integers). Unlike ``seed + index``, runs of nearby seeds share no object
    seeds (run 0's object 1 is not run 1's object 0)."""
    text = f"mirascene/object-seed/v1:{int(seed)}:{int(index)}"
    return int.from_bytes(hashlib.sha256(text.encode("ascii")).digest()[:8], "big")


def load_checkpoint(
    directory: str | os.PathLike | None = None,
) -> tuple[CoGenModel, SparseStructureVAE]:
    """The co-generation model and its VAE from a checkpoint folder (default: the shipped one).

    Both are read by :mod:`mirascene.model.checkpoint` (``from_pretrained``). Raises
    ``ValueError`` naming the folder or file when it is missing, corrupted or does not fit the
    model its ``config.json`` describes.
    """
    path = Path(DEFAULT_CHECKPOINT if directory is None else directory)
    if not path.is_dir():
        what = "the shipped checkpoint" if directory is None else "checkpoint folder"
        raise ValueError(f"{what} {path} does not exist")
    verify_checksums(path, required=directory is None)  # the shipped one must match its digests
    model = CoGenModel.from_pretrained(path)
    vae = SparseStructureVAE.from_pretrained(path / VAE_DIR)
    if vae.config != model.config.vae:
        raise ValueError(
            f"checkpoint file {path / VAE_DIR / CONFIG_NAME} does not match the model's VAE"
        )
    return model.eval(), vae.eval()


def file_digest(path: str | os.PathLike, full_limit: int = 512 << 20) -> str:
    """sha256 of a file; files over ``full_limit`` bytes hash their size and first and last
    16 MiB (a multi-GB checkpoint is not read in full on every run)."""
    h, size = hashlib.sha256(), os.path.getsize(path)
    with open(path, "rb") as f:
        if size <= full_limit:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        else:
            h.update(str(size).encode())
            h.update(f.read(16 << 20))
            f.seek(size - (16 << 20))
            h.update(f.read())
    return h.hexdigest()


class ModelPredictor:
    """``ModelPredictor(model, vae)(scene, crop, k) -> ObjectPrediction`` (see the module
    docstring); implements :class:`mirascene.reconstruction.pipeline.Predictor`.

    A Raw-pose or Coord-Cube checkpoint is sampled the same way (same conditions, crop point
    map included, same seeds); its prediction carries the pose decoded from the layout stream
    and no CCM (:mod:`mirascene.reconstruction.baselines`)."""

    def __init__(
        self,
        model: CoGenModel,
        vae: SparseStructureVAE,
        sampling: SamplingConfig | None = None,
        device: str | torch.device = "cpu",
        weights_id: str = "",
    ) -> None:
        self.device = torch.device(device)
        self.model, self.vae = model.to(self.device).eval(), vae.to(self.device).eval()
        self.sampling = sampling or SamplingConfig()
        self.weights_id = weights_id

    @classmethod
    def from_checkpoint(
        cls,
        directory: str | os.PathLike | None = None,
        sampling: SamplingConfig | None = None,
        device: str | torch.device = "cpu",
    ) -> ModelPredictor:
        path = Path(DEFAULT_CHECKPOINT if directory is None else directory)
        model, vae = load_checkpoint(directory)
        files = [path / WEIGHTS_NAME, path / VAE_DIR / WEIGHTS_NAME]
        return cls(model, vae, sampling, device, ":".join(file_digest(f) for f in files))

    @property
    def ccm_resolution(self) -> int:
        """``R`` of the model's crops (other crop sizes are resized to it and back)."""
        return self.model.config.layout.ccm_resolution

    @property
    def align_alpha(self) -> float:
        """The RANSAC inlier tolerance the checkpoint asks for (``layout.align_alpha``)."""
        return self.model.config.layout.align_alpha

    @property
    def occupancy_resolution(self) -> int:
        return self.model.config.vae.resolution

    def fingerprint(self) -> str:
        s = self.sampling
        seeds = f"seed={s.seed}:{SEEDING}"
        tau = s.layout_temperature
        return f"model:{self.weights_id}:steps={s.steps}:cfg={s.guidance_scale}:tau={tau}:{seeds}"

    @torch.no_grad()
    def __call__(self, scene, crop: ObjectCrop, index: int) -> ObjectPrediction:
        r, size = self.ccm_resolution, crop.image.shape[0]
        batch = {
            "image": _chw(np.asarray(scene.image, np.float32) / 255.0),
            "mask": _chw(np.asarray(scene.masks[index], np.float32)),
            "crop_image": _resize(_chw(crop.image), r, "bilinear"),
            "crop_mask": _resize(_chw(crop.mask.astype(np.float32)), r, "nearest"),
            "crop_pcm": _resize(
                _chw(crop_image(scene.depth.pcm, crop.box, "nearest")), r, "nearest"
            ),
        }
        batch = {k: v.to(self.device) for k, v in batch.items()}
        seed = object_seed(self.sampling.seed, index)
        generator = torch.Generator(self.device).manual_seed(seed)
        out = sample(
            self.model,
            self.model.encode_conditions(batch),
            steps=self.sampling.steps,
            guidance_scale=self.sampling.guidance_scale,
            generator=generator,
            layout_temperature=self.sampling.layout_temperature,
        )
        occupancy = self.vae.decode(out.geometry.float())[0, 0] > 0
        if self.model.config.layout.kind != "ccm":  # Raw / Coord Cube: the pose is decoded
            return layout_prediction(self.model.layout, out.layout, occupancy.cpu().numpy(), crop)
        ccm = _resize(self.model.layout.decode(out.layout.float()), size, "nearest")
        return ObjectPrediction(
            occupancy=occupancy.cpu().numpy(),
            ccm=ccm[0].permute(1, 2, 0).cpu().numpy().astype(np.float32),
            ccm_valid=np.asarray(crop.mask, bool).copy(),
        )


def load_predictor(
    checkpoint: str | os.PathLike | None = None,
    *,
    seed: int = 0,
    steps: int | None = None,
    guidance_scale: float | None = None,
    layout_temperature: float | None = None,
    device: str | None = None,
) -> ModelPredictor:
    """A :class:`ModelPredictor` from ``checkpoint`` (default: the shipped one); ``device``
    defaults to CUDA when available. Crops of any size are resized to the model's ``R``."""
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    sampling = SamplingConfig(
        steps=steps, guidance_scale=guidance_scale, layout_temperature=layout_temperature, seed=seed
    )
    return ModelPredictor.from_checkpoint(checkpoint, sampling, device)


def _chw(a: np.ndarray) -> torch.Tensor:
    t = torch.from_numpy(np.ascontiguousarray(a, np.float32))
    return (t.permute(2, 0, 1) if t.ndim == 3 else t[None])[None]


def _resize(x: torch.Tensor, size: int, mode: str) -> torch.Tensor:
    if x.shape[-1] == size:
        return x
    return F.interpolate(x, size=(size, size), mode=mode)


__all__ = [
    "DEFAULT_CHECKPOINT",
    "MAX_SAMPLING_STEPS",
    "SEEDING",
    "ModelPredictor",
    "SamplingConfig",
    "file_digest",
    "load_checkpoint",
    "load_predictor",
    "object_seed",
]
