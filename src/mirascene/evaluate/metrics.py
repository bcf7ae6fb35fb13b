"""Metrics of the paper's protocol (Sec. 3.1; Appendix "Metric Definitions and Computation").

Pure functions on arrays, batched over leading dimensions. Boxes are ``(..., 2, 3)`` arrays of
``[min corner, max corner]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirascene.geometry.transforms import rotation_angle
from mirascene.types import Sim3


def bounding_box(points: np.ndarray) -> np.ndarray:
    """Axis-aligned bounding box ``(..., 2, 3)`` of points ``(..., N, 3)``."""
    points = np.asarray(points, dtype=np.float64)
    return np.stack([points.min(-2), points.max(-2)], axis=-2)


def aabb_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3D-IoU ``(...)`` of axis-aligned boxes ``(..., 2, 3)``:
    ``vol(A n B) / (vol(A) + vol(B) - vol(A n B))`` with
    ``vol(A n B) = prod_k max(0, min(A_max, B_max)_k - max(A_min, B_min)_k)``; 0 when both
    boxes are empty."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    inter = np.prod(
        np.clip(
            np.minimum(a[..., 1, :], b[..., 1, :]) - np.maximum(a[..., 0, :], b[..., 0, :]), 0, None
        ),
        axis=-1,
    )
    vol_a = np.prod(np.clip(a[..., 1, :] - a[..., 0, :], 0, None), axis=-1)
    vol_b = np.prod(np.clip(b[..., 1, :] - b[..., 0, :], 0, None), axis=-1)
    union = vol_a + vol_b - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


@dataclass(frozen=True)
class PoseError:
    """Errors of an estimated canonical-to-camera Sim(3) against the ground truth."""

    rotation_deg: float
    """Geodesic angle of ``R_gt^T R_est`` in degrees."""
    scale_rel: float
    """``|s_est / s_gt - 1|``."""
    translation: float
    """``||t_est - t_gt||`` in camera units."""
    translation_rel: float
    """Translation error over the diagonal of the ground-truth posed object's box."""
    box_iou: float
    """3D-IoU of the axis-aligned camera-frame boxes of the object posed both ways."""


def pose_error(estimate: Sim3, truth: Sim3, canonical_points: np.ndarray) -> PoseError:
    """Compare two poses of one object given by ``(N, 3)`` canonical points (e.g. its surface
    samples or box corners)."""
    box_gt = bounding_box(truth.apply(canonical_points))
    box_est = bounding_box(estimate.apply(canonical_points))
    trans = float(np.linalg.norm(estimate.translation - truth.translation))
    return PoseError(
        rotation_deg=float(np.degrees(rotation_angle(truth.rotation, estimate.rotation))),
        scale_rel=abs(estimate.scale / truth.scale - 1.0),
        translation=trans,
        translation_rel=trans / float(np.linalg.norm(box_gt[1] - box_gt[0])),
        box_iou=float(aabb_iou(box_gt, box_est)),
    )


__all__ = ["PoseError", "aabb_iou", "bounding_box", "pose_error"]
