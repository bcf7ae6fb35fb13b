"""Stage ``segment``: instance masks for a scene that came without them, before ``crop``.

    image + depth -> Segmenter (mirascene.segment: geometric, SAM) -> masks (K, H, W) + scores

It is one scene-level stage cached like the per-object ones (:mod:`.stages`): its result is kept
in ``STAGES/segment/segment.npz`` under a key, a SHA-256 over the image, the depth (values,
validity, intrinsics), the segmenter's fingerprint (its settings; SAM's weights hash) and the
cache format; a rerun with the same key loads it, anything else (a changed input, a missing,
truncated or corrupt file, ``force``) computes it again. The masks then key every per-object
stage as user masks do, so unchanged masks reuse every later stage too.
"""

from __future__ import annotations

import io
import json
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from mirascene import __version__
from mirascene.formats.atomic import write_bytes_atomic
from mirascene.reconstruction.stages import FORMAT, digest
from mirascene.segment.files import write_segmentation
from mirascene.segment.types import Segmentation, Segmenter

SEGMENT = "segment"
"""The stage's name (``--force segment``; ``report.json``'s ``stages``)."""
FILE = "segment/segment.npz"
"""Where the stage result lies under the stage cache folder."""


@dataclass(frozen=True, eq=False)
class SegmentResult:
    """The ``segment`` stage of one scene."""

    segmentation: Segmentation
    key: str
    """The cache key it was computed or loaded under."""
    seconds: float
    cached: bool
    """Loaded from the cache (True) or computed."""

    def report(self) -> dict:
        """Its entry in ``report.json``'s ``stages`` (``computed`` / ``cached``: ``["scene"]``
        or empty, as the per-object stages list object indices)."""
        seg, done = self.segmentation, ["scene"]
        return {
            "seconds": self.seconds,
            "computed": [] if self.cached else done,
            "cached": done if self.cached else [],
            "method": seg.method,
            "masks": seg.count,
        }


def segment_key(image: np.ndarray, depth, fingerprint: str) -> str:
    """The cache key of segmenting ``image`` with ``depth`` (a ``DepthMap``) by a segmenter
    whose fingerprint is ``fingerprint``."""
    d = depth
    return digest(
        SEGMENT,
        FORMAT,
        __version__,
        np.asarray(image),
        (np.asarray(d.depth), np.asarray(d.valid, bool), d.camera.intrinsics),
        fingerprint,
    )


def run_segment(
    segmenter: Segmenter,
    image: np.ndarray,
    depth,
    cache_dir: str | os.PathLike | None = None,
    force: bool = False,
) -> SegmentResult:
    """The masks of ``image`` (``depth`` a ``DepthMap``): loaded from ``cache_dir`` when it
    holds them under this key (and not ``force``), else computed and stored there."""
    t0 = time.perf_counter()
    key = segment_key(image, depth, segmenter.fingerprint())
    path = None if cache_dir is None else Path(cache_dir) / FILE
    seg = None if path is None or force else _load(path, key)
    cached = seg is not None
    if seg is None:
        seg = segmenter(image, depth)
        if path is not None:
            _store(path, key, seg)
    return SegmentResult(seg, key, time.perf_counter() - t0, cached)


def apply_segmentation(scene, result: SegmentResult, out: str | os.PathLike | None = None):
    """``scene`` (a ``SceneInput``) with ``result``'s masks; with ``out``, the masks and their
    scores are written to ``out/masks/`` (:mod:`mirascene.segment.files`)."""
    seg = result.segmentation
    if out is not None:
        extra = {"seconds": round(result.seconds, 4), "cached": result.cached}
        write_segmentation(Path(out) / "masks", seg, **extra)
    return replace(scene, masks=seg.masks)


def _store(path: Path, key: str, seg: Segmentation) -> None:
    buf = io.BytesIO()
    meta = json.dumps({"key": key, "method": seg.method})
    np.savez_compressed(buf, _meta=np.array(meta), masks=seg.masks, scores=seg.scores)
    write_bytes_atomic(path, buf.getvalue())


def _load(path: Path, key: str) -> Segmentation | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["_meta"]))
            if meta.get("key") != key:
                return None
            return Segmentation(z["masks"], z["scores"], str(meta["method"]))
    except Exception:  # a missing, truncated or corrupt file is a miss, never a crash
        return None


__all__ = ["FILE", "SEGMENT", "SegmentResult", "apply_segmentation", "run_segment", "segment_key"]
