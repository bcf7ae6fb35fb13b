"""A whole scene through the geometric core: edge filter, correspondences and alignment.

A 518 x 518 synthetic view of 10 box objects (z-buffered splatting from
:func:`mirascene.demos.synthetic.synthesize_scene`) goes through ``extract_scene_correspondences``
(one
depth-edge score for the scene, Omega and the filter per object) and one RANSAC fit per object.
Two conditions: an exact CCM (oracle) and a CCM corrupted by the paper's long-tailed error
profile. There only about 15-25% of the pairs lie within the inlier threshold, so the early-stop
bound asks for 10^5 samples or more and RANSAC stops at its hard limit
(``AlignConfig.max_iterations``); the share of objects whose fit hit that limit is reported
(``hit_cap_share``). Timed on one thread, repeated, median reported; the peer is the same scene
solved by plain Umeyama on the same correspondences, in the same run.

Writes ``benchmarks/results/scene.json`` and prints a Markdown table.

    python benchmarks/scene.py [--objects 10] [--size 518] [--repeats 7] [--threads 1]
"""

from __future__ import annotations

import argparse
import sys

import common


def parse_args(argv=None) -> argparse.Namespace:
    p = common.parser(__doc__, "scene")
    p.add_argument("--objects", type=int, default=10)
    p.add_argument("--size", type=int, default=518)
    p.add_argument("--repeats", type=int, default=7)
    return p.parse_args(argv)


ARGS = parse_args()
common.pin_threads(ARGS.threads)

import time

import numpy as np

from mirascene.demos.alignment import box_corners
from mirascene.demos.synthetic import synthesize_scene
from mirascene.evaluate.metrics import pose_error
from mirascene.geometry import estimate_similarity, extract_scene_correspondences
from mirascene.geometry.config import AlignConfig


def solve_scene(scene, method: str):
    """Correspondences then one fit per object; returns fits and (correspond, align) seconds."""
    t0 = time.perf_counter()
    corr = extract_scene_correspondences(scene.ccms, scene.pcm, scene.masks)
    t1 = time.perf_counter()
    fits = [estimate_similarity(c.canonical, c.camera, method) for c in corr]
    t2 = time.perf_counter()
    return corr, fits, t1 - t0, t2 - t1


def run_condition(label: str, noise, method: str) -> dict:
    scene = synthesize_scene(
        np.random.default_rng(ARGS.seed), ARGS.objects, ARGS.size, ccm_noise=noise
    )
    solve_scene(scene, method)  # warm-up
    times = [solve_scene(scene, method) for _ in range(ARGS.repeats)]
    corr, fits = times[0][0], times[0][1]
    t_corr = float(np.median([t[2] for t in times]))
    t_align = float(np.median([t[3] for t in times]))
    errs = [
        pose_error(f.transform, p, box_corners(b))
        for f, p, b in zip(fits, scene.poses, scene.boxes)
    ]
    return {
        "condition": label,
        "method": method,
        "objects": ARGS.objects,
        "pairs_per_object": [len(c) for c in corr],
        "iterations": [f.iterations for f in fits],
        "hit_iteration_cap": [f.hit_iteration_cap for f in fits],
        "hit_cap_share": float(np.mean([f.hit_iteration_cap for f in fits])),
        "correspond_ms": 1e3 * t_corr,
        "align_ms": 1e3 * t_align,
        "total_ms": 1e3 * float(np.median([t[2] + t[3] for t in times])),
        "mean_box_iou": float(np.mean([e.box_iou for e in errs])),
        "median_rotation_deg": float(np.median([e.rotation_deg for e in errs])),
    }


def main() -> int:
    rows = [
        run_condition(label, noise, method)
        for label, noise in (("exact CCM", 0.0), ("paper-like CCM noise", "paper"))
        for method in ("ransac", "umeyama")
    ]
    for r in rows:
        peer = next(
            p for p in rows if p["condition"] == r["condition"] and p["method"] == "umeyama"
        )
        r["time_ratio_vs_umeyama"] = r["total_ms"] / peer["total_ms"]
    result = {
        "benchmark": "scene",
        "machine": common.machine(ARGS.threads),
        "settings": vars(ARGS),
        "max_iterations": AlignConfig().max_iterations,
        "rows": rows,
        "bar": {"total_ms_max": 100.0, "passed": all(r["total_ms"] < 100.0 for r in rows)},
    }
    common.write_json(ARGS.out, result)
    print(
        f"## One {ARGS.size} x {ARGS.size} scene, {ARGS.objects} objects, "
        f"{ARGS.threads} thread, median of {ARGS.repeats}\n"
    )
    print(
        "| condition | solver | correspond (ms) | align (ms) | total (ms) | x umeyama "
        "| mean box 3D-IoU | median rot err (deg) | median samples | hit cap |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['condition']} | {r['method']} | {r['correspond_ms']:.1f} | "
            f"{r['align_ms']:.1f} | {r['total_ms']:.1f} | {r['time_ratio_vs_umeyama']:.2f} | "
            f"{r['mean_box_iou']:.3f} | {r['median_rotation_deg']:.2f} | "
            f"{np.median(r['iterations']):.0f} | {100 * r['hit_cap_share']:.0f}% |"
        )
    print(f"\nRANSAC hard limit: {result['max_iterations']} samples per object")
    print(f"\nbar (< 100 ms per scene): {'PASS' if result['bar']['passed'] else 'FAIL'}")
    print(f"wrote {ARGS.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
