"""Where ``mira-scene reconstruct`` gets its masks: ``--masks auto|sam|DIR|M0.png ...``.

- ``M0.png M1.png ...``: one binary mask per object (the user's);
- ``DIR``: the ``mask_NNN.png`` files of a folder in order (a case's ``input/``), or else its
  ``NNN.png`` files (the ``masks/`` of an earlier reconstruction);
- ``auto``: the geometric segmenter (:class:`mirascene.segment.geometric.GeometricSegmenter`:
  supporting plane removed, depth-aware connected components; no weights);
- ``sam``: SAM from the local folder ``--sam-weights DIR`` (:mod:`mirascene.segment.sam`).

With ``auto`` and ``sam`` the ``segment`` stage runs before ``crop``, is cached in
``OUT/stages/segment/`` and writes the masks and scores to ``OUT/masks/``
(:mod:`mirascene.reconstruction.segmentation`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

SEGMENTERS = ("auto", "sam")


def add_mask_arguments(p: argparse.ArgumentParser) -> None:
    """``--masks`` and the SAM options."""
    p.add_argument(
        "--masks",
        nargs="+",
        metavar="MASK",
        help="one binary PNG per object, a folder of mask_NNN.png, 'auto' (segment from depth: "
        "objects on a floor or table) or 'sam' (SAM, with --sam-weights)",
    )
    p.add_argument("--sam-weights", metavar="DIR", help="local SAM folder (save_pretrained)")
    p.add_argument(
        "--sam-preset",
        choices=("paper", "tiny"),
        default="paper",
        help="SAM point grid: paper 32 x 32, tiny 8 x 8 (default: paper)",
    )


def masks_mode(args: argparse.Namespace) -> str | None:
    """``auto``, ``sam``, ``dir``, ``files``, or None (no ``--masks``)."""
    masks = getattr(args, "masks", None)
    if not masks:
        return None
    if len(masks) == 1 and masks[0] in SEGMENTERS:
        return masks[0]
    if len(masks) == 1 and Path(masks[0]).is_dir():
        return "dir"
    return "files"


def mask_paths(args: argparse.Namespace) -> list[Path]:
    """The mask files of ``--masks`` (a folder's ``mask_NNN.png`` in order, or the files)."""
    if masks_mode(args) != "dir":
        return [Path(m) for m in args.masks]
    folder = Path(args.masks[0])
    paths = sorted(folder.glob("mask_[0-9]*.png")) or sorted(folder.glob("[0-9][0-9][0-9]*.png"))
    if not paths:
        raise ValueError(f"{folder}: no mask_NNN.png (or NNN.png) files in this --masks folder")
    return paths


def check_mask_arguments(args: argparse.Namespace) -> None:
    mode = masks_mode(args)
    if args.sam_weights and mode != "sam":
        raise ValueError("--sam-weights goes with --masks sam")
    if mode == "sam" and not args.sam_weights:
        raise ValueError("--masks sam needs --sam-weights DIR (a local SAM weights folder)")
    if mode in SEGMENTERS and args.oracle:
        raise ValueError(f"--oracle needs the case's own masks, not --masks {mode}")


def build_segmenter(args: argparse.Namespace):
    """The segmenter of ``--masks auto|sam`` (None for mask files)."""
    mode = masks_mode(args)
    if mode == "auto":
        from mirascene.segment.geometric import GeometricSegmenter

        return GeometricSegmenter()
    if mode == "sam":
        from mirascene.segment.config import sam_preset
        from mirascene.segment.sam import SamSegmenter

        return SamSegmenter(args.sam_weights, sam_preset(args.sam_preset))
    return None


def segment_into(args: argparse.Namespace, segmenter, scene, folder: Path):
    """``(scene with the segmented masks, SegmentResult)``: the ``segment`` stage cached in
    ``folder/stages`` (``--force segment`` recomputes it), masks written to ``folder/masks``."""
    from mirascene.reconstruction.segmentation import SEGMENT, apply_segmentation, run_segment

    force = SEGMENT in (args.force or ())
    result = run_segment(segmenter, scene.image, scene.depth, folder / "stages", force=force)
    return apply_segmentation(scene, result, folder), result


def stage_force(args: argparse.Namespace) -> tuple[str, ...]:
    """``--force`` for the per-object stages: ``segment`` forces every one of them."""
    from mirascene.reconstruction.segmentation import SEGMENT
    from mirascene.reconstruction.stages import STAGES

    force = tuple(args.force or ())
    return (*(s for s in force if s != SEGMENT), *((STAGES[0],) if SEGMENT in force else ()))


__all__ = [
    "SEGMENTERS",
    "add_mask_arguments",
    "build_segmenter",
    "check_mask_arguments",
    "mask_paths",
    "masks_mode",
    "segment_into",
    "stage_force",
]
