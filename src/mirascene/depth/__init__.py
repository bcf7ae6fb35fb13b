"""Depth sources: files, RGB-D pairs, point maps and case folders behind one type,
:class:`DepthMap`; scale-and-shift alignment for relative depth."""

from mirascene.depth.files import (
    DepthMap,
    load_case_depth,
    load_depth,
    load_pcm,
    load_rgbd,
    make_camera,
)
from mirascene.depth.scale_shift import ScaleShift, fit_scale_shift

__all__ = [
    "DepthMap",
    "ScaleShift",
    "fit_scale_shift",
    "load_case_depth",
    "load_depth",
    "load_pcm",
    "load_rgbd",
    "make_camera",
]
