"""Pure, batched geometry: cameras and point maps, crops, correspondences, similarity fits."""

from mirascene import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "align": (
            "adaptive_threshold",
            "estimate_similarity",
            "ransac_iterations",
            "residuals",
        ),
        "camera": (
            "depth_from_pcm",
            "depth_valid_mask",
            "fov_from_intrinsics",
            "intrinsics_from_fov",
            "pixel_of_uv",
            "project_points",
            "unproject_depth",
        ),
        "closed_form": (
            "SimilarityBatch",
            "horn_similarity",
            "similarity_from_moments",
            "umeyama",
        ),
        "correspondences": (
            "depth_edge_score",
            "extract_correspondences",
            "extract_scene_correspondences",
        ),
        "crop": (
            "crop_box_from_mask",
            "crop_image",
            "crop_object",
            "mask_bbox",
            "paste_crop",
        ),
        "joint": ("estimate_joint_similarity",),
    },
)
