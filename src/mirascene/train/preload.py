"""Training data held in memory: every sample read once, batches gathered by index.

The loop's original data path reads each batch from its ``.npz`` files, collates it and, for
the co-generation stages, encodes its occupancies with the frozen VAE at every step: on two CPU
cores the VAE encoding alone costs about as much as the transformer's step. :class:`Preloaded`
does that work once:

    SampleDataset --(read once, only the keys the stage uses)--> stacked tensors
    frozen VAE --(posterior mean, in chunks)--> latents (B, C, D, D, D)
    step k: indices of the sampler's k-th batch -> index_select of every tensor

The batches hold the same values in the same order as the loader's (the same
:class:`~mirascene.train.data.ResumableSampler`), and the posterior mean is deterministic, so a
run gives the same losses either way (up to the float rounding of batched convolutions).
Full views and masks are resized to the encoder's input size on reading, which is what the
encoder would do at every step (:func:`~mirascene.model.encoders.resize_images`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import torch
from tqdm import tqdm

from mirascene.model.encoders import resize_images
from mirascene.train.distributed import World, gather_blocks, split_range

FLOW_KEYS = ("image", "mask", "crop_image", "crop_mask", "ccm", "ccm_valid", "crop_pcm")
"""Batch keys of the co-generation stages (``occupancy`` becomes the latent)."""
BASELINE_KEYS = {"ccm": (), "raw": ("raw_pose",), "coord_cube": ("coord_cube",)}
"""Extra keys of each layout's targets."""
RESIZED = ("image", "mask")
"""Keys resized to the encoder's input size when read (the conditions' first two types)."""


def vae_latent_shape(vae) -> tuple[int, ...]:
    """``(C, D, D, D)`` of a VAE's latent."""
    c = vae.config
    return (c.latent_channels, *(c.latent_resolution,) * 3)


def stage_keys(stage: str, layout: str) -> tuple[str, ...]:
    """Batch keys the loop needs for ``stage`` with ``layout`` (``vae``: the occupancy)."""
    if stage == "vae":
        return ("occupancy",)
    return FLOW_KEYS + BASELINE_KEYS[layout]


class Preloaded:
    """A dataset's samples as stacked tensors (occupancy as ``bool``), plus VAE latents.

    Args:
        dataset: a ``SampleDataset`` (anything whose items are dicts of tensors).
        keys: the batch keys to keep (:func:`stage_keys`).
        image_size: resize ``image`` and ``mask`` to this square (the encoder's input size);
            ``None`` keeps them.
        vae: a frozen VAE: its posterior means of the occupancies become ``latent`` and the
            occupancies are not kept; ``None`` keeps ``occupancy``.
        chunk: samples per VAE encoding call.
        progress: show progress bars while reading and encoding.
        world: under ``torchrun``, each process encodes its block of the samples and the
            latents are gathered (every process holds them all).
    """

    def __init__(
        self,
        dataset,
        keys: Sequence[str],
        image_size: int | None = None,
        vae: torch.nn.Module | None = None,
        chunk: int = 64,
        progress: bool = False,
        world: World | None = None,
    ) -> None:
        wanted = tuple(keys) + (("occupancy",) if vae is not None else ())
        columns: dict[str, list[torch.Tensor]] = {k: [] for k in wanted}
        for i in tqdm(range(len(dataset)), desc="preload", disable=not progress, unit="sample"):
            item = dataset[i]
            for k in wanted:
                v = item[k]
                if k in RESIZED and image_size is not None:
                    v = resize_images(v[None], image_size)[0]
                columns[k].append(v.bool() if k == "occupancy" else v)
        self.tensors = {k: torch.stack(v) for k, v in columns.items()}
        if vae is not None:
            occupancy = self.tensors.pop("occupancy")
            mine = range(len(occupancy)) if world is None else split_range(len(occupancy), world)
            device = next(vae.parameters()).device
            starts = range(mine.start, mine.stop, chunk)
            bar = tqdm(starts, desc="latents", disable=not progress, unit="chunk")
            with torch.no_grad():
                parts = [
                    vae.encode(occupancy[i : min(i + chunk, mine.stop)].to(device).float())
                    .mean.float()
                    .cpu()
                    for i in bar
                ]
            block = torch.cat(parts) if parts else torch.zeros(0, *vae_latent_shape(vae))
            latents = block if world is None else gather_blocks(block, len(occupancy), world)
            self.tensors["latent"] = latents

    def __len__(self) -> int:
        return len(next(iter(self.tensors.values())))

    @property
    def nbytes(self) -> int:
        """Bytes held."""
        return sum(t.numel() * t.element_size() for t in self.tensors.values())

    def batch(self, indices: Sequence[int], device: torch.device | str = "cpu") -> dict:
        """The batch of ``indices`` (occupancy as float, as the loader gives it)."""
        idx = torch.as_tensor(list(indices), dtype=torch.long)
        out = {}
        for k, t in self.tensors.items():
            v = t.index_select(0, idx)
            out[k] = (v.float() if k == "occupancy" else v).to(device, non_blocking=True)
        return out

    def batches(self, order: Iterator[int], batch_size: int, device) -> Iterator[dict]:
        """Consecutive ``batch_size`` indices of ``order`` as batches (the last incomplete
        one dropped, as the loader's ``drop_last``)."""
        chunk: list[int] = []
        for i in order:
            chunk.append(i)
            if len(chunk) == batch_size:
                yield self.batch(chunk, device)
                chunk = []


__all__ = ["BASELINE_KEYS", "FLOW_KEYS", "Preloaded", "stage_keys"]
