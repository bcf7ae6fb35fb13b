"""The data order of a run: seeded, sharded over processes, resumable mid-epoch.

Each epoch is ``DistributedSampler``'s permutation of the dataset (seeded by ``seed`` and the
epoch; with one process it is a seeded shuffle), and :class:`ResumableSampler` skips the samples
this process already consumed. ``(epoch, position)`` is all a checkpoint needs to continue the
order exactly.
"""

from __future__ import annotations

from collections.abc import Iterator

from torch.utils.data import DataLoader, Dataset, Sampler
from torch.utils.data.distributed import DistributedSampler

from mirascene.train.distributed import World


class ResumableSampler(Sampler[int]):
    """``DistributedSampler`` (shuffled, seeded) that starts an epoch at ``position``."""

    def __init__(self, dataset: Dataset, world: World, seed: int) -> None:
        self.base = DistributedSampler(
            dataset, num_replicas=world.size, rank=world.rank, shuffle=True, seed=seed
        )
        self.position = 0

    def set_epoch(self, epoch: int, position: int = 0) -> None:
        """Order of ``epoch``, skipping its first ``position`` samples (of this process)."""
        self.base.set_epoch(epoch)
        self.position = position

    @property
    def per_epoch(self) -> int:
        """Samples of one epoch on this process."""
        return self.base.num_samples

    def __iter__(self) -> Iterator[int]:
        return iter(list(self.base)[self.position :])

    def __len__(self) -> int:
        return self.per_epoch - self.position


def build_loader(
    dataset: Dataset, world: World, batch_size: int, seed: int, num_workers: int = 0
) -> tuple[DataLoader, ResumableSampler]:
    """A ``DataLoader`` over :class:`ResumableSampler` (incomplete batches dropped).

    Raises:
        ValueError: fewer samples per process than ``batch_size`` (no step could run).
    """
    sampler = ResumableSampler(dataset, world, seed)
    if sampler.per_epoch < batch_size:
        raise ValueError(
            f"{len(dataset)} training samples over {world.size} process(es) give "
            f"{sampler.per_epoch} per process, fewer than batch_size {batch_size}"
        )
    loader = DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=sampler,
        drop_last=True,
        num_workers=num_workers,
        pin_memory=world.device.type == "cuda",
    )
    return loader, sampler


def check_sizes(dataset: Dataset, model_config, where: str) -> None:
    """Refuse data whose sizes do not fit the model (e.g. ``paper`` data for a ``tiny`` model).

    Raises:
        ValueError: naming the data directory, the sizes found and the sizes expected.
    """
    if len(dataset) == 0:
        raise ValueError(f"{where}: no samples (after the family filters)")
    item = dataset[0]
    found = (item["occupancy"].shape[-1], item["ccm"].shape[-1])
    expected = (model_config.vae.resolution, model_config.layout.ccm_resolution)
    if found != expected:
        raise ValueError(
            f"{where}: samples have occupancy {found[0]}^3 and CCM {found[1]} px, the model "
            f"expects {expected[0]}^3 and {expected[1]} px (data made with another preset?)"
        )


__all__ = ["ResumableSampler", "build_loader", "check_sizes"]
