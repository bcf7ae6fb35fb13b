"""Evaluation: the paper's object-geometry and scene-layout metrics (pure, batched)."""

from mirascene.evaluate.metrics import PoseError, aabb_iou, bounding_box, pose_error

__all__ = ["PoseError", "aabb_iou", "bounding_box", "pose_error"]
