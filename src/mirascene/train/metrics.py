"""Run logs on rank 0: ``metrics.jsonl`` (one JSON object per log step, a script can read it)
and TensorBoard scalars when ``torch.utils.tensorboard`` imports (skipped silently otherwise)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

METRICS = "metrics.jsonl"
TENSORBOARD = "tensorboard"


class MetricsLog:
    """Append-only metrics of a run directory.

    Args:
        directory: the run directory.
        resume_step: on resume, lines of steps after this one (written after the checkpoint the
            run resumes from) are dropped, so the file reads as one uninterrupted run.
        tensorboard: also write TensorBoard scalars (when available).
    """

    def __init__(
        self, directory: str | os.PathLike, resume_step: int | None = None, tensorboard=True
    ):
        self.path = Path(directory) / METRICS
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if resume_step is None:
            self.path.write_text("")
        elif self.path.exists():
            kept = [
                line for line in self.path.read_text().splitlines() if _step(line) <= resume_step
            ]
            self.path.write_text("".join(line + "\n" for line in kept))
        self.writer = _tensorboard(Path(directory) / TENSORBOARD) if tensorboard else None

    def write(self, record: dict) -> None:
        """One line; ``record`` needs a ``step``. Non-finite numbers are written as ``null``."""
        clean = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in record.items()
        }
        with self.path.open("a") as f:
            f.write(json.dumps(clean) + "\n")
        if self.writer is not None:
            for k, v in clean.items():
                if k != "step" and isinstance(v, int | float):
                    self.writer.add_scalar(k, v, record["step"])

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _step(line: str) -> int:
    try:
        return int(json.loads(line)["step"])
    except (ValueError, KeyError, TypeError):
        return 1 << 62  # an unreadable line (a torn write) is dropped


def _tensorboard(path: Path):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(os.fspath(path))


def read_metrics(directory: str | os.PathLike) -> list[dict]:
    """The records of a run's ``metrics.jsonl``."""
    path = Path(directory) / METRICS
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


__all__ = ["METRICS", "MetricsLog", "read_metrics"]
