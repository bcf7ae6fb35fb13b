"""Robust Sim(3) alignment: the project's RANSAC against Open3D, and the solver ablation.

Same correspondences for every solver (N = 3000, the paper's long-tailed error profile, 30%
gross outliers by default), measured side by side in one run:

1. speed and accuracy: ``estimate_similarity(method="ransac")`` against Open3D's
   ``registration_ransac_based_on_correspondence`` with
   ``TransformationEstimationPointToPoint(with_scaling=True)``, the same threshold ``delta``,
   sample size, confidence and iteration budget, followed by an inlier refit;
2. the paper's solver ablation (Appendix "Correspondence Errors and Alignment Robustness"):
   mean 3D-IoU of the posed object's box for plain Umeyama, RANSAC + Umeyama and IRLS-Huber.

Writes ``benchmarks/results/align.json`` and prints Markdown tables. Threads are pinned to one
(``--threads``) before NumPy and Open3D load, so both sides run on the same single core.

    python benchmarks/align.py [--trials 100] [--points 3000] [--outliers 0.3] [--threads 1]
"""

from __future__ import annotations

import argparse
import sys

import common


def parse_args(argv=None) -> argparse.Namespace:
    p = common.parser(__doc__, "align")
    p.add_argument("--trials", type=int, default=100, help="objects per condition")
    p.add_argument("--points", type=int, default=3000, help="correspondences per object")
    p.add_argument("--outliers", type=float, default=0.3, help="fraction of gross outliers")
    return p.parse_args(argv)


ARGS = parse_args()
common.pin_threads(ARGS.threads)


import numpy as np

from mirascene.demos.alignment import (
    COLUMNS,
    default_solvers,
    format_table,
    make_object_cases,
    single_object_trials,
    summarize,
)
from mirascene.geometry import adaptive_threshold, residuals
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.types import Sim3


def open3d_solver(cfg: AlignConfig, max_iterations: int):
    """Open3D's correspondence RANSAC plus one least-squares refit on its inliers."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    est = reg.TransformationEstimationPointToPoint(with_scaling=True)
    criteria = reg.RANSACConvergenceCriteria(max_iterations, cfg.success_probability)

    def solve(src: np.ndarray, dst: np.ndarray) -> Sim3:
        delta = adaptive_threshold(dst, cfg.alpha)
        ps = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
        pd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(dst))
        ids = np.arange(len(src), dtype=np.int32)
        corr = o3d.utility.Vector2iVector(np.stack([ids, ids], 1))
        res = reg.registration_ransac_based_on_correspondence(
            ps, pd, corr, delta, est, cfg.sample_size, [], criteria
        )
        t = Sim3.from_matrix(np.asarray(res.transformation))
        inl = ids[residuals(t, src, dst) < delta]
        if len(inl) >= 3:
            refit = est.compute_transformation(
                ps, pd, o3d.utility.Vector2iVector(np.stack([inl, inl], 1))
            )
            t = Sim3.from_matrix(np.asarray(refit))
        return t

    return solve


def main() -> int:
    try:
        import open3d  # noqa: F401
    except ImportError as err:
        print(
            f"benchmarks/align.py needs the bench extra (pip install -e '.[bench]'): {err}",
            file=sys.stderr,
        )
        return 1
    cfg = AlignConfig()
    cases = make_object_cases(ARGS.trials, ARGS.points, ARGS.outliers, "paper", ARGS.seed)
    ours = default_solvers(cfg)
    peers = {
        "mirascene ransac": ours["ransac"],
        f"open3d ransac ({cfg.max_iterations} it) + refit": open3d_solver(cfg, cfg.max_iterations),
        "open3d ransac (100000 it) + refit": open3d_solver(cfg, 100_000),
    }
    for solve in peers.values():  # warm up imports and caches
        solve(cases[0].src, cases[0].dst)
    speed = summarize(single_object_trials(cases, peers))
    base = next(r for r in speed if r["method"].startswith("open3d ransac (1000 "))
    mine = speed[0]
    for r in speed:
        r["time_ratio_vs_open3d_same_budget"] = r["median_ms"] / base["median_ms"]
    bar = {
        "time_ratio": mine["median_ms"] / base["median_ms"],
        "time_ratio_max": 0.2,
        "rotation_no_worse": mine["rotation_deg"] <= base["rotation_deg"],
        "scale_no_worse": mine["scale_rel"] <= base["scale_rel"],
    }
    bar["passed"] = bar["time_ratio"] <= 0.2 and bar["rotation_no_worse"] and bar["scale_no_worse"]

    ablation = {}
    for label, outliers in (
        ("paper-like noise", 0.0),
        (f"+ {ARGS.outliers:.0%} outliers", ARGS.outliers),
    ):
        rows = summarize(
            single_object_trials(
                make_object_cases(ARGS.trials, ARGS.points, outliers, "paper", ARGS.seed + 1), ours
            )
        )
        iou = {r["method"]: r["mean_box_iou"] for r in rows}
        ablation[label] = {
            "rows": rows,
            "ransac_vs_umeyama": iou["ransac"] / iou["umeyama"] - 1,
            "irls_vs_ransac": iou["irls"] / iou["ransac"] - 1,
        }

    result = {
        "benchmark": "align",
        "machine": common.machine(ARGS.threads, open3d=__import__("open3d").__version__),
        "settings": {
            "trials": ARGS.trials,
            "points": ARGS.points,
            "outliers": ARGS.outliers,
            "noise": "paper",
            "seed": ARGS.seed,
            "config": cfg.__dict__,
        },
        "speed": speed,
        "bar": bar,
        "ablation": ablation,
        "paper_ablation": {"ransac_vs_umeyama": 0.134, "irls_vs_ransac": 0.010},
    }
    common.write_json(ARGS.out, result)

    print(
        f"## RANSAC vs Open3D ({ARGS.trials} objects x {ARGS.points} pairs, paper-like noise, "
        f"{ARGS.outliers:.0%} outliers, {ARGS.threads} thread)\n"
    )
    cols = (*COLUMNS, ("time_ratio_vs_open3d_same_budget", "time / open3d", "{:.3f}"))
    print(format_table(speed, cols))
    print(
        f"\nbar (time <= 0.2 x Open3D, rotation and scale no worse): "
        f"{'PASS' if bar['passed'] else 'FAIL'} (ratio {bar['time_ratio']:.3f})\n"
    )
    for label, abl in ablation.items():
        print(f"## Solver ablation, {label}\n")
        print(format_table(abl["rows"]))
        print(
            f"\n3D-IoU: RANSAC vs Umeyama {abl['ransac_vs_umeyama']:+.1%} (paper +13.4%), "
            f"IRLS vs RANSAC {abl['irls_vs_ransac']:+.1%} (paper +1.0%)\n"
        )
    print(f"wrote {ARGS.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
