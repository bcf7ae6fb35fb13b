"""Exact ray-cast renderer for the synthetic data engine: RGB, depth, instance ids, amodal
masks, normals and Canonical Coordinate Maps of posed meshes (Embree through trimesh)."""

from mirascene.render.backgrounds import Background, BackgroundKind
from mirascene.render.environment import ground_plane, level_camera_pose
from mirascene.render.intersect import Hits, Strategy, camera_rays, cast
from mirascene.render.raycast import DepthView, RenderResult, render, render_depth
from mirascene.render.shading import DEFAULT_LIGHT, GREY, lambert, sample_texture, surface_albedo

__all__ = [
    "DEFAULT_LIGHT",
    "GREY",
    "Background",
    "BackgroundKind",
    "DepthView",
    "Hits",
    "RenderResult",
    "Strategy",
    "camera_rays",
    "cast",
    "ground_plane",
    "lambert",
    "level_camera_pose",
    "render",
    "render_depth",
    "sample_texture",
    "surface_albedo",
]
