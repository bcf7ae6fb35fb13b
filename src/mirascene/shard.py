"""``--shard i/n``: split a list of work items over independent processes.

Item ``j`` belongs to shard ``j mod n``; every item is processed from its own seed, so the union
of the shards' outputs is the same as one unsharded run, whatever scheduler (SLURM arrays,
torchrun, Ray, a shell loop) starts them.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Shard:
    """Shard ``index`` of ``count`` (0-based)."""

    index: int = 0
    count: int = 1

    def __post_init__(self) -> None:
        if not (self.count >= 1 and 0 <= self.index < self.count):
            raise ValueError(f"shard must be i/n with 0 <= i < n, got {self.index}/{self.count}")

    @staticmethod
    def parse(text: str) -> Shard:
        """``"i/n"`` -> ``Shard(i, n)``; a clear ``ValueError`` otherwise."""
        try:
            i, n = (int(p) for p in text.split("/"))
        except ValueError:
            raise ValueError(f"shard must look like i/n (e.g. 0/4), got {text!r}") from None
        return Shard(i, n)

    def items(self, total: int) -> range:
        """The item numbers of this shard among ``range(total)``."""
        return range(self.index, total, self.count)

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"
