"""Depth sources: files, RGB-D pairs, point maps, case folders and monocular models (MoGe,
Depth Anything; local weights only) behind one type, :class:`DepthMap`; scale-and-shift
alignment for relative depth."""

from mirascene import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "files": (
            "DepthMap",
            "load_case_depth",
            "load_depth",
            "load_pcm",
            "load_rgbd",
            "make_camera",
        ),
        "monocular": (
            "align_to_reference",
            "estimate_depth",
        ),
        "scale_shift": (
            "ScaleShift",
            "fit_scale_shift",
        ),
    },
)
