"""Depth sources: files, RGB-D pairs, point maps, case folders and monocular models (MoGe,
Depth Anything; local weights only) behind one type, :class:`DepthMap`; scale-and-shift
alignment for relative depth."""

from mirascene.depth.files import (
    DepthMap,
    load_case_depth,
    load_depth,
    load_pcm,
    load_rgbd,
    make_camera,
)
from mirascene.depth.monocular import align_to_reference, estimate_depth
from mirascene.depth.scale_shift import ScaleShift, fit_scale_shift

__all__ = [
    "DepthMap",
    "ScaleShift",
    "align_to_reference",
    "estimate_depth",
    "fit_scale_shift",
    "load_case_depth",
    "load_depth",
    "load_pcm",
    "load_rgbd",
    "make_camera",
]
