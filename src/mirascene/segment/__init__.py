"""The ``segment`` stage: instance masks from an image and its depth, without hand labelling.

- :class:`~mirascene.segment.geometric.GeometricSegmenter`: weights-free, for objects standing
  on a floor or a table (the supporting plane removed, depth-aware connected components);
- :class:`~mirascene.segment.sam.SamSegmenter`: SAM from a local weights folder, point-grid
  prompts, filtering and non-maximum suppression (imported on use: it needs ``transformers``).

Both follow :class:`~mirascene.segment.types.Segmenter` and return a
:class:`~mirascene.segment.types.Segmentation`; :mod:`mirascene.segment.files` writes it to and
reads it from ``OUT/masks/``.
"""

from mirascene import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "config": (
            "GeometricConfig",
            "SamConfig",
            "sam_preset",
        ),
        "geometric": ("GeometricSegmenter",),
        "types": (
            "Segmentation",
            "Segmenter",
        ),
    },
)
