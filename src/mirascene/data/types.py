"""The data engine's training record: one object view with its crop, CCM, point map and
occupancy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mirascene.geometry.types import CropBox, PinholeCamera, Sim3


@dataclass(frozen=True, eq=False)
class ObjectSample:
    """One training sample of the data engine: an object seen in a view, with its supervision.

    Object-level samples see one object alone; scene-level samples see it among others, so
    the mask and CCM cover only what is visible while the occupancy stays complete (amodal).
    """

    image: np.ndarray
    """``(H, W, 3)`` uint8 full view."""
    mask: np.ndarray
    """``(H, W)`` bool visible mask."""
    box: CropBox
    """Square crop around ``mask``."""
    crop_image: np.ndarray
    """``(R, R, 3)`` uint8 crop of the view (bilinear, zero padded)."""
    crop_mask: np.ndarray
    """``(R, R)`` bool crop of ``mask`` (nearest)."""
    crop_ccm: np.ndarray
    """``(R, R, 3)`` float32 CCM target in crop space (nearest), zero where invalid."""
    crop_ccm_valid: np.ndarray
    """``(R, R)`` bool: crop pixels that see the object."""
    crop_pcm: np.ndarray
    """``(R, R, 3)`` float32 camera-frame points of the crop (the baselines' geometry cue),
    zero where the depth is invalid."""
    occupancy: np.ndarray
    """``(N, N, N)`` bool canonical surface occupancy (complete, amodal)."""
    pose: Sim3
    """Ground-truth canonical-to-camera transform."""
    camera: PinholeCamera
    asset: str
    """``Asset.name`` of the object."""
    family: str
    occlusion: float
    """``1 - visible / amodal`` pixel count (0 for an object seen alone)."""
    view: str
    """Identifier of the view (shared by the objects of one scene)."""
    index: int
    """Object index within the view."""
