"""torchrun plumbing: the process group from the environment torchrun sets (``RANK``,
``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR``, ``MASTER_PORT``), gloo on CPU and NCCL on CUDA.
A plain ``python`` run is a world of one and starts no process group."""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class World:
    """This process's place in the run."""

    rank: int
    """Global rank (0 checkpoints and logs)."""
    size: int
    """Number of processes."""
    device: torch.device
    """``cuda:LOCAL_RANK`` when CUDA is available, else ``cpu``."""

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.size > 1


def init_world(device: str | None = None) -> World:
    """Join the torchrun process group (when ``WORLD_SIZE > 1``) and pick the device.

    Args:
        device: ``"cpu"`` or ``"cuda"`` to force one; default CUDA when available.
    """
    size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = torch.cuda.is_available() if device is None else device == "cuda"
    if cuda and not torch.cuda.is_available():
        raise ValueError("device 'cuda' asked for, but CUDA is not available")
    dev = torch.device("cuda", local) if cuda else torch.device("cpu")
    if cuda:
        torch.cuda.set_device(dev)
    if size > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if cuda else "gloo")
    return World(rank, size, dev)


def close_world(world: World) -> None:
    """Leave the process group (if this run joined one)."""
    if world.distributed and dist.is_initialized():
        dist.destroy_process_group()


def mean_over_world(value: torch.Tensor, world: World) -> torch.Tensor:
    """The mean of a scalar tensor over all processes (itself in a world of one)."""
    if not world.distributed:
        return value.detach()
    v = value.detach().clone()
    dist.all_reduce(v, op=dist.ReduceOp.SUM)
    return v / world.size


def split_range(count: int, world: World) -> range:
    """This process's contiguous block of ``range(count)`` (blocks of ``ceil(count / size)``)."""
    per = -(-count // world.size)
    return range(min(world.rank * per, count), min((world.rank + 1) * per, count))


def gather_blocks(block: torch.Tensor, count: int, world: World) -> torch.Tensor:
    """Every process's :func:`split_range` block of a ``(count, ...)`` tensor, concatenated in
    rank order (the block itself in a world of one)."""
    if not world.distributed:
        return block
    per = -(-count // world.size)
    padded = block.new_zeros((per, *block.shape[1:]))
    padded[: len(block)] = block
    parts = [torch.empty_like(padded) for _ in range(world.size)]
    dist.all_gather(parts, padded.to(world.device))
    return torch.cat(parts)[:count].to(block.device)


def barrier(world: World) -> None:
    if world.distributed:
        dist.barrier()


__all__ = [
    "World",
    "barrier",
    "close_world",
    "gather_blocks",
    "init_world",
    "mean_over_world",
    "split_range",
]
