"""Stage ``predict`` and ``align`` for the paper's layout baselines, Raw pose and Coord Cube.

A checkpoint trained with ``--layout raw`` or ``--layout coord_cube`` has no CCM: its layout
stream *is* the pose. :class:`~mirascene.reconstruction.predict.ModelPredictor` samples such a
model exactly as it samples the CCM model (same conditions, same per-object seed, same flow
sampler and guidance) and hands the layout sample to :func:`layout_prediction`, which

- decodes the pose with the stream's own ``decode_pose``: Raw reads ``(log s, q, t)`` off its 8
  tokens (``s = exp(x_0)``, ``R = R(q / |q|)``, ``t = scene_scale x_{5:8}``); Coord Cube takes
  the least-squares Sim(3) (Umeyama) from the canonical grid centres ``x_j`` to the predicted
  scene points ``y_j``, ``min sum_j |y_j - (s R x_j + t)|^2``;
- decodes the occupancy with the VAE, as for the CCM model;
- returns an :class:`~mirascene.reconstruction.types.ObjectPrediction` that carries that
  ``pose`` and an empty CCM (every pixel invalid: a baseline predicts no pixel-aligned
  canonical coordinates, so ``ccm/NNN.npy`` is all zeros and the 3D-2D correspondence
  protocol has no CCM rows for it).

The ``align`` stage then takes the decoded pose as the object's fit (:func:`decoded_fit`,
status ``ok``, method ``layout``) instead of fitting CCM pairs, and every later stage (mesh,
assemble, export, ``mira-scene evaluate``) is the same for all three layouts.

**The geometry cue is the same for all three layouts.** Every layout gets ``crop_pcm``, the
object's crop of the scene point map of the *input* depth (``scene.depth.pcm``, cropped with
the object's crop box, nearest, at the model's ``R``): the very point map the CCM method's
pose is later aligned to. What differs is only how each stream reads it, which is what the
paper compares:

- CCM with ``LayoutConfig.ccm_point_map`` (the ``tiny`` preset): pixel-aligned, as 3 more
  channels beside the crop RGB and mask, centred and scaled on the mask
  (:func:`mirascene.model.layouts.normalized_point_map`; the pose is left to the alignment).
  The ``paper`` preset's CCM model does not read it; its pose still comes from it;
- Raw and Coord Cube (always): the absolute scene points ``P(u) / scene_scale`` and their
  validity, patch-embedded (``point_map_patch``) into extra condition tokens of the layout
  stream (``CoGenModel.encode_conditions``): absolute, because the stream has to output the
  absolute pose.
"""

from __future__ import annotations

import numpy as np

from mirascene.geometry.align import adaptive_threshold, summarize_fit
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.points import finite_rows
from mirascene.geometry.types import Correspondences, ObjectCrop, Sim3, SimilarityFit
from mirascene.reconstruction.types import ObjectPrediction

DECODED = "layout"
"""``SimilarityFit.method`` of a pose decoded from the layout stream (``poses.json``)."""


def decoded_pose(layout, sample) -> Sim3 | None:
    """The pose of one object from a baseline's layout sample ``(1, ...)`` (the stream's
    ``decode_pose``), or None when it is not a finite similarity (the object then fails)."""
    try:
        (pose,) = layout.decode_pose(sample.float())
    except ValueError:  # e.g. a Coord Cube of coincident points: scale 0
        return None
    ok = np.isfinite(pose.rotation).all() and np.isfinite(pose.translation).all()
    return pose if ok else None


def layout_prediction(layout, sample, occupancy: np.ndarray, crop: ObjectCrop) -> ObjectPrediction:
    """A baseline's prediction: ``occupancy (N, N, N)`` bool, the pose of ``sample`` and an
    empty CCM of the crop's size (see the module docstring)."""
    size = crop.image.shape[0]
    return ObjectPrediction(
        occupancy=np.asarray(occupancy, bool),
        ccm=np.zeros((size, size, 3), np.float32),
        ccm_valid=np.zeros((size, size), bool),
        pose=decoded_pose(layout, sample),
    )


def decoded_fit(
    pose: Sim3, pairs: Correspondences | None = None, config: AlignConfig | None = None
) -> SimilarityFit:
    """The ``align`` stage's fit of an object whose pose was decoded: ``pose`` itself, status
    ``ok``, method :data:`DECODED`, no iterations. Its residual statistics are over ``pairs``
    when there are any (inliers within the adaptive threshold ``alpha ||max P - min P||``),
    else empty (a baseline has no CCM pairs)."""
    cfg = config or AlignConfig()
    src = np.zeros((0, 3)) if pairs is None else np.asarray(pairs.canonical, np.float64)
    dst = np.zeros((0, 3)) if pairs is None else np.asarray(pairs.camera, np.float64)
    usable = finite_rows(src) & finite_rows(dst)
    delta = adaptive_threshold(dst[usable], cfg.alpha) if usable.sum() >= 2 else 0.0
    return summarize_fit(pose, src, dst, usable, delta, 0, 0, "ok", DECODED)


__all__ = ["DECODED", "decoded_fit", "decoded_pose", "layout_prediction"]
