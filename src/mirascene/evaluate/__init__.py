"""Evaluation: the paper's object-geometry and scene-layout metrics (pure, batched), the robust
ICP alignment primitive, the pairing of predicted with ground-truth objects by id, and the
protocol that applies them to predicted scenes (``metrics``, ``icp``, ``pairing``, ``protocol``,
with ``alignment`` and ``correspondence``; docs/metrics.md describes each metric, its direction
and the worst-case values of objects a prediction lacks)."""

from mirascene import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "icp": (
            "IcpResult",
            "estimate_normals",
            "icp_point_to_plane",
            "icp_point_to_point",
            "trimmed_chamfer",
            "voxel_downsample",
        ),
        "metrics": (
            "CorrespondenceScore",
            "IcpRotation",
            "NearestDistances",
            "PoseError",
            "SurfaceSamples",
            "aabb_iou",
            "add_s",
            "bounding_box",
            "chamfer_distance",
            "correspondence_score",
            "diameter",
            "earth_movers_distance",
            "f_score",
            "icp_rotation_error",
            "mask_iou",
            "nearest_distances",
            "pose_error",
            "psnr",
            "sample_surface",
        ),
        "pairing": (
            "Prediction",
            "object_id",
            "pair_objects",
            "read_prediction",
        ),
        "protocol": (
            "HIGHER_IS_BETTER",
            "METRICS",
            "CorrespondenceResult",
            "EvaluationConfig",
            "EvaluationFrame",
            "ObjectResult",
            "SceneResult",
            "Summary",
            "evaluate_case",
            "evaluate_correspondence",
            "evaluate_scene",
            "evaluation_frame",
            "summarize",
        ),
        "robust_icp": (
            "RobustIcpConfig",
            "RobustIcpResult",
        ),
    },
)
