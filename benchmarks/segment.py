"""The geometric segmenter (``reconstruct --masks auto``) on generated scenes of objects standing
on a ground plane, against the renderer's visible masks.

Scenes come from the data engine (``mirascene.data.generate``, procedural asset families, 3 to
8 objects, seed 2026 by default: no test uses it), their ground-truth depth and camera. Per
scene the segmenter's masks are matched to the ground-truth visible masks by the Hungarian
assignment on 2D IoU (``mirascene.evaluate.matching``, IoU >= 0.5). Reported:

- matched mask IoU: the mean IoU of the matched visible objects (visible: >= 200 pixels);
- found: the share of visible objects that are matched;
- visible objects whose mask touches another object's in the image (the occlusions a
  depth jump must cut);
- false positives per scene (masks matched to no ground-truth object, visible or not);
- seconds per scene of the segmenter alone (one thread);
- where it fails: each visible object that is missed or matched below IoU 0.85, by cause:
  ``touching`` (its best mask covers >= 20% of another object too: merged with a neighbour),
  ``split`` (two or more masks each cover >= 20% of it), ``thin`` (>= 30% of its pixels are in
  parts under 5 px wide, lost by a 5 x 5 opening), ``small`` (< 500 pixels), ``other``.

A second, controlled table measures the documented limits on ray-cast boxes and poles on a
floor (level camera 1.6 high, pitch 0.45, 60 degrees, ``--image-size`` px, 6 placements each):
two equal boxes side by side at the same depth with a gap of 0, 1, 5, 20 cm (found: both boxes
matched), and a 1 m pole of radius 1, 2, 5 cm standing alone (found: the pole matched).

Writes ``benchmarks/results/segment.json`` and prints Markdown tables.

    python benchmarks/segment.py [--scenes 24] [--image-size 256] [--seed 2026] [--threads 1]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import common


def parse_args(argv=None) -> argparse.Namespace:
    p = common.parser(__doc__, "segment")
    p.set_defaults(seed=2026)
    p.add_argument("--scenes", type=int, default=24, help="generated scenes (default: 24)")
    p.add_argument("--image-size", type=int, default=256, help="square views (default: 256)")
    p.add_argument("--min-objects", type=int, default=3)
    p.add_argument("--max-objects", type=int, default=8)
    p.add_argument("--visible", type=int, default=200, help="least pixels of a visible object")
    return p.parse_args(argv)


ARGS = parse_args()
common.pin_threads(ARGS.threads)

from dataclasses import asdict, replace

import numpy as np
from scipy import ndimage

from mirascene.assets import AssetLibrary
from mirascene.data.config import data_preset
from mirascene.data.generate import generate
from mirascene.depth import load_case_depth
from mirascene.evaluate.matching import match_masks
from mirascene.formats.cases import find_cases, read_case
from mirascene.segment import GeometricConfig, GeometricSegmenter

GOOD_IOU = 0.85
CAUSES = ("touching", "split", "thin", "small", "other")


def failure_cause(g: int, gt: np.ndarray, pred: np.ndarray) -> str:
    """Why visible ground-truth object ``g`` was missed or matched poorly (module docstring)."""
    mask = gt[g]
    area = mask.sum()
    cover = (pred & mask).sum((1, 2)) / area if len(pred) else np.zeros(0)  # of g by each mask
    if len(pred):
        best = int(np.argmax(cover))
        others = [(pred[best] & gt[j]).sum() / gt[j].sum() for j in range(len(gt)) if j != g]
        if cover[best] > 0.2 and others and max(others) >= 0.2:
            return "touching"
        if (cover >= 0.2).sum() >= 2:
            return "split"
    opened = ndimage.binary_opening(mask, structure=np.ones((5, 5), bool))
    if (mask & ~opened).sum() >= 0.3 * area:
        return "thin"
    if area < 500:
        return "small"
    return "other"


def _render(parts, size):
    """``(image, DepthMap, visible masks)`` of ``parts`` (``(mesh, (x, y, z))`` in a Z-up world,
    z the base height) on a floor, seen as in ``tests/segment/test_geometric.py``."""
    from mirascene.assets.types import PosedObject
    from mirascene.depth import DepthMap
    from mirascene.geometry.types import PinholeCamera, Sim3
    from mirascene.render import render
    from mirascene.render.environment import ground_plane, level_camera_pose

    w2c = level_camera_pose(1.6, 0.45).matrix
    camera = PinholeCamera.from_fov(np.deg2rad(60), size, size)
    objects = []
    for mesh, (x, y, z) in parts:
        world = np.eye(4)
        world[:3, 3] = (x, y, z - mesh.bounds[0, 2])
        objects.append(PosedObject(mesh, Sim3.from_matrix(w2c @ world)))
    floor = PosedObject(ground_plane(size=60.0), Sim3.from_matrix(w2c))
    res = render(objects, camera, environment=[floor], amodal=False)
    valid = np.isfinite(res.depth) & (res.depth > 0)
    depth = DepthMap(np.where(valid, res.depth, 0).astype(np.float32), valid, camera, "render")
    return np.clip(res.rgb * 255, 0, 255).astype(np.uint8), depth, res.masks


def stress_table(segmenter, size: int) -> list[dict]:
    """The controlled limits (module docstring): per condition, the share of trials in which
    every object was matched and the mean matched IoU."""
    import trimesh

    rng = np.random.default_rng(ARGS.seed)
    rows = []
    conditions = [("touching boxes", f"gap {g * 100:g} cm", g) for g in (0.0, 0.01, 0.05, 0.2)]
    conditions += [("thin pole", f"radius {r * 100:g} cm", r) for r in (0.01, 0.02, 0.05)]
    for kind, label, value in conditions:
        found, ious, t0 = 0, [], time.perf_counter()
        for _ in range(6):
            x, y = rng.uniform(-0.6, 0.6), rng.uniform(3.5, 5.0)
            if kind == "touching boxes":
                box = trimesh.creation.box((0.6, 0.6, 0.6))
                parts = [(box, (x - 0.3 - value / 2, y, 0)), (box, (x + 0.3 + value / 2, y, 0))]
            else:
                parts = [(trimesh.creation.cylinder(radius=value, height=1.0), (x, y, 0))]
            image, depth, truth = _render(parts, size)
            m = match_masks(segmenter(image, depth).masks, truth)
            found += None not in m.gt_to_pred
            ious += list(m.matched_iou)
        rows.append(
            {
                "case": kind,
                "condition": label,
                "found_share": found / 6,
                "matched_iou_mean": float(np.mean(ious)) if ious else float("nan"),
                "seconds": (time.perf_counter() - t0) / 6,
            }
        )
    return rows


def run_scene(case_dir: Path, segmenter) -> dict:
    case, depth = read_case(case_dir), load_case_depth(case_dir)
    t0 = time.perf_counter()
    seg = segmenter(case.image, depth)
    seconds = time.perf_counter() - t0
    matching = match_masks(seg.masks, case.masks)
    area = case.masks.sum((1, 2))
    visible = [g for g in range(case.num_objects) if area[g] >= ARGS.visible]
    ious, failures = [], []
    grown = [ndimage.binary_dilation(case.masks[g]) for g in visible]
    others = [case.masks[[j for j in range(case.num_objects) if j != g]].any(0) for g in visible]
    adjacent = sum(bool((a & o).any()) for a, o in zip(grown, others))
    for g in visible:
        p = matching.gt_to_pred[g]
        iou = 0.0 if p is None else float(matching.iou[p, g])
        if p is not None:
            ious.append(iou)
        if p is None or iou < GOOD_IOU:
            cause = failure_cause(g, case.masks, seg.masks)
            failures.append(
                {
                    "object": g,
                    "pixels": int(area[g]),
                    "iou": iou,
                    "cause": cause,
                    "missed": p is None,
                }
            )
    return {
        "scene": case_dir.name,
        "objects": case.num_objects,
        "visible": len(visible),
        "adjacent": adjacent,
        "found": len(ious),
        "matched_iou": ious,
        "masks": seg.count,
        "false_positives": len(matching.false_positives),
        "seconds": seconds,
        "failures": failures,
    }


def main() -> int:
    cfg = replace(
        data_preset("tiny"),
        image_size=ARGS.image_size,
        scene_objects=(ARGS.min_objects, ARGS.max_objects),
        min_visible_pixels=16,
    )
    segmenter = GeometricSegmenter(GeometricConfig())
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        library = AssetLibrary(sources=("procedural",), seed=ARGS.seed)
        generate("scenes", tmp, ARGS.scenes, cfg, library, seed=ARGS.seed, progress=False)
        generation = time.perf_counter() - t0
        rows = [run_scene(c, segmenter) for c in find_cases(Path(tmp) / "cases")]
    stress = stress_table(segmenter, ARGS.image_size)
    ious = [v for r in rows for v in r["matched_iou"]]
    visible = sum(r["visible"] for r in rows)
    found = sum(r["found"] for r in rows)
    fails = [f for r in rows for f in r["failures"]]
    table = {
        c: {
            "missed": sum(f["cause"] == c and f["missed"] for f in fails),
            "low_iou": sum(f["cause"] == c and not f["missed"] for f in fails),
        }
        for c in CAUSES
    }
    summary = {
        "scenes": len(rows),
        "objects": sum(r["objects"] for r in rows),
        "visible_objects": visible,
        "found": found,
        "found_share": found / max(visible, 1),
        "visible_adjacent": sum(r["adjacent"] for r in rows),
        "matched_iou_mean": float(np.mean(ious)) if ious else float("nan"),
        "matched_iou_median": float(np.median(ious)) if ious else float("nan"),
        "false_positives_per_scene": float(np.mean([r["false_positives"] for r in rows])),
        "seconds_per_scene": float(np.mean([r["seconds"] for r in rows])),
        "failures": table,
        "targets": {"matched_iou_mean": 0.85, "found_share": 0.9},
    }
    result = {
        "benchmark": "segment",
        "settings": {
            "seed": ARGS.seed,
            "scenes": ARGS.scenes,
            "image_size": ARGS.image_size,
            "objects": [ARGS.min_objects, ARGS.max_objects],
            "visible_pixels": ARGS.visible,
            "match_iou": 0.5,
            "good_iou": GOOD_IOU,
            "segmenter": asdict(segmenter.config),
        },
        "machine": common.machine(ARGS.threads),
        "generation_seconds": generation,
        "summary": summary,
        "scenes": rows,
        "limits": stress,
    }
    common.write_json(ARGS.out, result)
    s = summary
    print(
        f"## Geometric segmenter, {s['scenes']} scenes ({ARGS.image_size} px, seed {ARGS.seed})\n"
    )
    print(
        "| Matched IoU (mean) | Found (visible >= 200 px) | False positives / scene | s / scene |"
    )
    print("| ---: | ---: | ---: | ---: |")
    print(
        f"| {s['matched_iou_mean']:.3f} | {found}/{visible} = {s['found_share']:.1%} | "
        f"{s['false_positives_per_scene']:.2f} | {s['seconds_per_scene']:.3f} |"
    )
    print(
        f"\n{s['visible_adjacent']} of {visible} visible objects touch another object's mask in "
        "the image (occlusion; the data engine keeps footprints apart on the ground)."
    )
    print(f"\n## Failures (missed, or matched at IoU < {GOOD_IOU})\n")
    print("| Cause | Missed | Low IoU |")
    print("| --- | ---: | ---: |")
    for c in CAUSES:
        print(f"| {c} | {table[c]['missed']} | {table[c]['low_iou']} |")
    print("\n## Limits (controlled renders, 6 trials each)\n")
    print("| Case | Condition | All objects found | Matched IoU |")
    print("| --- | --- | ---: | ---: |")
    for r in stress:
        iou = r["matched_iou_mean"]
        print(f"| {r['case']} | {r['condition']} | {r['found_share']:.0%} | {iou:.3f} |")
    print(f"\nwrote {ARGS.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
