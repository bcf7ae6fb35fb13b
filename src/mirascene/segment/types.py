"""The hand-offs of the ``segment`` stage: a :class:`Segmentation` and the :class:`Segmenter`
interface every segmenter (geometric, SAM) implements.

    Segmenter(image (H, W, 3) uint8, depth DepthMap) -> Segmentation(masks (K, H, W), scores (K,))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mirascene.depth import DepthMap


@dataclass(frozen=True, eq=False)
class Segmentation:
    """Instance masks of one image with a score each, best first (scores descending)."""

    masks: np.ndarray
    """``(K, H, W)`` bool, pairwise disjoint; ``K`` may be 0."""
    scores: np.ndarray
    """``(K,)`` float in ``[0, 1]``: the segmenter's confidence in each mask (see its docs)."""
    method: str
    """Which segmenter made it (``geometric``, ``sam``, ``files``)."""

    def __post_init__(self) -> None:
        masks = np.asarray(self.masks, dtype=bool)
        scores = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        if masks.ndim != 3 or len(scores) != len(masks):
            raise ValueError(f"segmentation: masks {masks.shape} and {len(scores)} scores")
        object.__setattr__(self, "masks", masks)
        object.__setattr__(self, "scores", scores)

    @property
    def count(self) -> int:
        return int(self.masks.shape[0])

    @staticmethod
    def empty(height: int, width: int, method: str) -> Segmentation:
        return Segmentation(np.zeros((0, height, width), bool), np.zeros(0), method)


class Segmenter(Protocol):
    """The ``segment`` stage: an image and its depth (point map) to instance masks."""

    def __call__(self, image: np.ndarray, depth: DepthMap) -> Segmentation: ...

    def fingerprint(self) -> str:
        """A string that changes whenever the masks could change (settings, weights hash); it
        keys the cached ``segment`` stage."""
        ...


__all__ = ["Segmentation", "Segmenter"]
