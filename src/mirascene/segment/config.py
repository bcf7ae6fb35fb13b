"""Settings of the segmenters: :class:`GeometricConfig` (plane removal + depth-aware connected
components) and :class:`SamConfig` (SAM with a point grid), with the ``paper`` / ``tiny``
presets of :func:`sam_preset` (the geometric settings are relative to depth and image size, so
one set serves every resolution)."""

from __future__ import annotations

from dataclasses import dataclass

from mirascene.config import check_preset, require


@dataclass(frozen=True)
class GeometricConfig:
    """The weights-free segmenter of objects standing on a floor or a table
    (:mod:`mirascene.segment.geometric`)."""

    plane_threshold: float = 0.01
    """Inlier distance of the robust supporting-plane fit, as a fraction of the median depth."""
    plane_iterations: int = 1000
    """Most RANSAC samples of the plane fit."""
    seed: int = 0
    """Seed of the plane fit's sampling."""
    core_height: float = 0.015
    """A pixel is surely off the plane when its height above it exceeds this fraction of its
    depth; an instance needs at least ``min_area`` such pixels."""
    fringe_height: float = 0.004
    """Instances grow into the pixels higher than this fraction of their depth (the parts of an
    object near the plane, e.g. its base)."""
    depth_jump: float = 0.04
    """Two neighbouring pixels (4-connected) belong to one instance when their depths differ by
    at most this fraction of the nearer one (a depth discontinuity separates instances)."""
    merge_area: float = 0.25
    """A component smaller than this fraction of a neighbouring one joins it when the smallest
    depth jump across their boundary is below ``merge_jump`` (a face seen at a grazing angle)."""
    merge_jump: float = 0.12
    """Largest relative depth jump, ``|d(u) - d(v)| / min(d(u), d(v))``, across which a small
    fragment joins its neighbour."""
    min_area: float = 0.001
    """Fragments with fewer core pixels than this fraction of the image (and than
    ``min_pixels``) are dropped."""
    min_pixels: int = 12
    """Lower bound of the fragment size in pixels, whatever the image size."""
    max_area: float = 0.5
    """Instances larger than this fraction of the image are no objects (a wall, a second
    plane) and are dropped."""
    fill_holes: bool = True
    """Add to an instance the holes it encloses whose pixels lie off the plane or have no depth
    (not the plane seen through a handle)."""

    def __post_init__(self) -> None:
        positive = ("plane_threshold", "core_height", "depth_jump", "min_area", "max_area")
        for name in (*positive, "merge_jump"):
            require(self, name, getattr(self, name) > 0, "must be > 0")
        require(
            self,
            "fringe_height",
            0 <= self.fringe_height <= self.core_height,
            "must be in [0, core_height]",
        )
        require(self, "plane_iterations", self.plane_iterations >= 1, "must be >= 1")
        require(self, "min_pixels", self.min_pixels >= 1, "must be >= 1")
        require(self, "max_area", self.max_area <= 1, "must be <= 1")
        require(self, "merge_area", 0 <= self.merge_area <= 1, "must be in [0, 1]")


@dataclass(frozen=True)
class SamConfig:
    """Automatic masks of a local SAM checkpoint (:mod:`mirascene.segment.sam`)."""

    points_per_side: int = 32
    """The prompts: a ``points_per_side x points_per_side`` grid of single foreground points
    over the image (SAM's automatic mask generator uses 32)."""
    points_per_batch: int = 64
    """Prompts per forward pass of the mask decoder."""
    iou_threshold: float = 0.88
    """Masks whose predicted IoU is below this are dropped."""
    stability_threshold: float = 0.95
    """Masks whose stability score (IoU of the mask logits thresholded at ``+offset`` and
    ``-offset``) is below this are dropped."""
    stability_offset: float = 1.0
    """Logit offset of the stability score."""
    nms_iou: float = 0.7
    """Non-maximum suppression: a mask overlapping a better one by more IoU than this is
    dropped."""
    min_area: float = 0.001
    """Masks smaller than this fraction of the image are dropped."""
    max_area: float = 0.5
    """Masks larger than this fraction of the image (the floor, the background) are dropped."""
    device: str = "cpu"
    """Torch device of the model."""

    def __post_init__(self) -> None:
        require(self, "points_per_side", self.points_per_side >= 1, "must be >= 1")
        require(self, "points_per_batch", self.points_per_batch >= 1, "must be >= 1")
        for name in ("iou_threshold", "stability_threshold", "nms_iou"):
            require(self, name, 0 <= getattr(self, name) <= 1, "must be in [0, 1]")
        require(self, "stability_offset", self.stability_offset >= 0, "must be >= 0")
        require(
            self,
            "min_area",
            0 <= self.min_area < self.max_area <= 1,
            "must be 0 <= min_area < max_area <= 1",
        )


def sam_preset(name: str = "paper") -> SamConfig:
    """``paper``: SAM's automatic generator (a 32 x 32 point grid); ``tiny``: an 8 x 8 grid
    (every mechanism, 16x fewer decoder passes, for CPUs)."""
    check_preset(name)
    return SamConfig(points_per_side=8) if name == "tiny" else SamConfig()


__all__ = ["GeometricConfig", "SamConfig", "sam_preset"]
