"""Pure, batched geometry: cameras and point maps, crops, correspondences, similarity fits."""

from mirascene.geometry.align import (
    adaptive_threshold,
    estimate_similarity,
    ransac_iterations,
    residuals,
)
from mirascene.geometry.camera import (
    depth_from_pcm,
    depth_valid_mask,
    fov_from_intrinsics,
    intrinsics_from_fov,
    pixel_of_uv,
    project_points,
    unproject_depth,
)
from mirascene.geometry.closed_form import SimilarityBatch, horn_similarity, umeyama
from mirascene.geometry.correspondences import (
    depth_edge_score,
    extract_correspondences,
    extract_scene_correspondences,
)
from mirascene.geometry.crop import (
    crop_box_from_mask,
    crop_image,
    crop_object,
    mask_bbox,
    paste_crop,
)
from mirascene.geometry.joint import estimate_joint_similarity

__all__ = [
    "SimilarityBatch",
    "adaptive_threshold",
    "crop_box_from_mask",
    "crop_image",
    "crop_object",
    "depth_edge_score",
    "depth_from_pcm",
    "depth_valid_mask",
    "estimate_joint_similarity",
    "estimate_similarity",
    "extract_correspondences",
    "extract_scene_correspondences",
    "fov_from_intrinsics",
    "horn_similarity",
    "intrinsics_from_fov",
    "mask_bbox",
    "paste_crop",
    "pixel_of_uv",
    "project_points",
    "ransac_iterations",
    "residuals",
    "umeyama",
    "unproject_depth",
]
