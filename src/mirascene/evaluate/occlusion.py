"""Results grouped by the ground-truth objects' occlusion (the paper's buckets).

Every GT object of a generated case has an occlusion rate ``o = 1 - visible / amodal`` pixels
(``CASE/gt/occlusion.json``, :mod:`mirascene.formats.occlusion`). The paper reports its
metrics per bucket of ``o``:

- ``< 0.2`` (``0 <= o < 0.2``), ``0.2-0.6`` (``0.2 <= o <= 0.6``), ``> 0.6`` (``o > 0.6``).

Within a bucket every object weighs the same (a scene's objects fall into different buckets,
so the scene-equal mean of the main table does not apply): the bucket's value of a metric is
the mean of its finite values over the bucket's objects, failed objects included at their
worst-case values, as in the main table. Objects without an occlusion rate (a case without the
file) are in no bucket; scenes that are error rows have no objects.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

BUCKETS = ("< 0.2", "0.2-0.6", "> 0.6")
"""The paper's occlusion buckets, from the least occluded."""


def bucket_of(occlusion: float) -> str | None:
    """The bucket of an occlusion rate (None for NaN: no rate)."""
    if occlusion is None or not math.isfinite(occlusion):
        return None
    if occlusion < 0.2:
        return BUCKETS[0]
    return BUCKETS[1] if occlusion <= 0.6 else BUCKETS[2]


@dataclass(frozen=True)
class BucketSummary:
    """Object-equal means of one occlusion bucket."""

    bucket: str
    """One of :data:`BUCKETS`."""
    objects: int
    """GT objects in the bucket."""
    placed: int
    """Of them, those the predictions placed."""
    means: dict[str, float]
    """Per metric, the mean of the finite values over the bucket's objects (NaN if none)."""


def with_occlusion(result, occlusion: Sequence[float]):
    """``result`` (a ``SceneResult``) with each object's ``occlusion`` set from the case's rates
    (indexed by the object's id)."""
    objects = tuple(
        dataclasses.replace(o, occlusion=float(occlusion[o.index])) for o in result.objects
    )
    return dataclasses.replace(result, objects=objects)


def summarize_by_occlusion(results: Sequence, metrics: Sequence[str]) -> tuple[BucketSummary, ...]:
    """One :class:`BucketSummary` per bucket that holds an object of the scenes ``results``
    without error (``SceneResult`` s), in :data:`BUCKETS` order; empty when no object has an
    occlusion rate."""
    members: dict[str, list] = {b: [] for b in BUCKETS}
    for r in results:
        if r.error is None:
            for o in r.objects:
                b = bucket_of(getattr(o, "occlusion", float("nan")))
                if b is not None:
                    members[b].append(o)
    out = []
    for b, objs in members.items():
        if not objs:
            continue
        means = {}
        for m in metrics:
            v = np.array([getattr(o, m) for o in objs], dtype=np.float64)
            v = v[np.isfinite(v)]
            means[m] = float(v.mean()) if len(v) else float("nan")
        out.append(BucketSummary(b, len(objs), sum(o.placed for o in objs), means))
    return tuple(out)


__all__ = ["BUCKETS", "BucketSummary", "bucket_of", "summarize_by_occlusion", "with_occlusion"]
