"""Exact ray-cast renderer for the synthetic data engine: RGB, depth, instance ids, amodal
masks, normals and Canonical Coordinate Maps of posed meshes (Embree through trimesh)."""

from mirascene import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "backgrounds": (
            "Background",
            "BackgroundKind",
        ),
        "environment": (
            "ground_plane",
            "level_camera_pose",
        ),
        "intersect": (
            "Hits",
            "Strategy",
            "camera_rays",
            "cast",
        ),
        "raycast": (
            "DepthView",
            "RenderResult",
            "render",
            "render_depth",
        ),
        "shading": (
            "DEFAULT_LIGHT",
            "GREY",
            "lambert",
            "sample_texture",
            "surface_albedo",
        ),
    },
)
