"""Evaluation protocol: seconds per 10-object scene, and the same metrics with Open3D's ICP.

Synthetic 10-object scenes from the data engine (518 x 518 camera) are the ground truth; each
prediction perturbs every object's mesh (one subdivision, vertex jitter) and pose (yaw error,
small tilt, translation, scale; now and then a 90 or 180 degree yaw flip, the typical failure).
Each scene is then evaluated four times with the default sample counts (20480 per object, EMD on
1024), in the same run and on the same (pinned) threads:

1. ``ours``: :func:`mirascene.evaluate.evaluate_scene` as shipped (the numba kernels of
   :mod:`mirascene.evaluate.kernels`: a compiled pass per ICP iteration with cached
   correspondences on a uniform grid, the grid's exact nearest neighbours for CD, F-score,
   ADD-S and the yaw pre-score, and the EMD's assignment by an epsilon-scaling auction);
2. ``open3d``: the protocol as the issue measured it, on the standard libraries: its two
   alignment primitives built on Open3D's ``registration_icp``
   (``TransformationEstimationPointToPoint`` for the seed, coarse and ICP-Rot fits,
   ``TransformationEstimationPointToPlane(TukeyLoss)`` for the fine stage) and Open3D's voxel
   downsampling, the nearest-neighbour distances by ``scipy.spatial.cKDTree`` and the EMD's
   assignment by ``scipy.optimize.linear_sum_assignment``; the yaw seeds (turns about the
   joint box centre) and the normalisations are shared;
3. ``open3d_grid_metrics``: ``open3d`` with ours' nearest-neighbour distances and assignment
   (so that the ratio to it isolates the ICP);
4. ``ours_without_numba``: ``ours`` where numba is missing: a fresh k-d tree query of every
   point in every ICP iteration, numpy sums, ``cKDTree`` distances, scipy's assignment (the
   code before the kernels, and their reference).

Reported: seconds per scene of each (and their ratios), the objects placed (all of them: these
predictions have no failures), and per metric the largest absolute difference over all objects
between ``ours`` and ``open3d`` (checked against the tolerances in ``TOLERANCE``) and between
``ours`` and ``ours_without_numba`` (the same computation: rounding only); and the EMD's
assignments of the ``ours`` side timed again alone, by the auction kernel and by scipy's
``linear_sum_assignment`` on the same costs, with the largest difference of their EMDs. Writes
``benchmarks/results/evaluate.json`` and prints Markdown tables.

    python benchmarks/evaluate.py [--scenes 3] [--objects 10] [--threads 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import common


def parse_args(argv=None) -> argparse.Namespace:
    p = common.parser(__doc__, "evaluate")
    p.add_argument("--scenes", type=int, default=3, help="scenes to evaluate")
    p.add_argument("--objects", type=int, default=10, help="objects per scene")
    p.add_argument("--samples", type=int, default=20480, help="surface samples per object")
    return p.parse_args(argv)


ARGS = parse_args()
common.pin_threads(ARGS.threads)


import numpy as np

from mirascene.evaluate import (
    METRICS,
    EvaluationConfig,
    IcpRotation,
    RobustIcpConfig,
    RobustIcpResult,
    earth_movers_distance,
    evaluate_scene,
    trimmed_chamfer,
)
from mirascene.geometry.transforms import axis_angle_to_matrix, project_to_rotation, rotation_z
from mirascene.geometry.types import Sim3

TOLERANCE = {
    "cd": 2e-4,
    "fscore": 1e-3,
    "emd": 2e-3,
    "iou_3d": 1e-3,
    "icp_rot": 1e-6,
    "iou_2d": 0.0,
    "add_s": 0.0,
}
"""Largest allowed ``|ours - open3d|`` per object (ICP-Rot in degrees). Point-to-point ICP
agrees to rounding (ICP-Rot), and so does a point-to-plane step (both compose its rotation as
Euler Z-Y-X); the robust ICP's fine stage may still stop at slightly different points of a
flat objective on poor fits (CD 2e-4 is 0.3% of such an object's CD; with the exponential map
one object of CD 0.076 once differed by 5.3e-4). ADD-S and 2D-IoU use no ICP and must be
identical."""


def make_scenes(count: int, objects: int, seed: int):
    """``(gt_objects, pred_objects, camera, c2w)`` per scene."""
    from mirascene.assets import AssetLibrary
    from mirascene.data.config import data_preset
    from mirascene.data.generate import make_view, view_case
    from mirascene.formats.glb import SceneObject

    cfg = dataclasses.replace(data_preset("tiny"), scene_objects=(objects, objects), image_size=518)
    lib = AssetLibrary(sources=("procedural",))
    out = []
    for j in range(count):
        case = view_case(make_view("scenes", j, lib, cfg, seed))
        rng = np.random.default_rng([seed, j])
        w2c = np.linalg.inv(case.c2w)
        pred = []
        for o in case.objects:
            mesh = o.mesh.subdivide()
            mesh.vertices += rng.normal(0, 0.005, mesh.vertices.shape)
            size = float(np.ptp(o.posed_mesh().vertices, 0).max())
            yaw = rng.normal(0, np.deg2rad(8)) + (rng.random() < 0.2) * rng.choice([0.5, 1]) * np.pi
            tilt = axis_angle_to_matrix(np.r_[rng.normal(0, np.deg2rad(2), 2), 0.0])
            centre = (case.c2w @ np.r_[o.pose.translation, 1.0])[:3]
            world = np.eye(4)
            world[:3, :3] = rotation_z(yaw) @ tilt * np.exp(rng.normal(0, 0.05))
            world[:3, 3] = centre - world[:3, :3] @ centre + rng.normal(0, 0.03 * size, 3)
            pose = Sim3.from_matrix(w2c @ world @ case.c2w @ o.pose.matrix, atol=1e-6)
            pred.append(SceneObject(o.name, mesh, pose))
        out.append((case.objects, pred, case.camera, case.c2w))
    return out


def open3d_robust_icp(source, target, up, target_normals, config: RobustIcpConfig):
    """:func:`mirascene.evaluate.robust_icp`'s stages with Open3D's ICP and downsampling."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    both = np.concatenate([source, target])
    lo, hi = both.min(0), both.max(0)
    centre, extent = (lo + hi) / 2, max(float((hi - lo).max()), 1e-12)
    src, dst = (source - centre) / extent, (target - centre) / extent
    up = np.asarray(up, float) / np.linalg.norm(up)
    vox, cfg = config.voxel, config
    cloud = lambda x: o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x))
    p2p = reg.TransformationEstimationPointToPoint()
    crit = lambda n: reg.ICPConvergenceCriteria(cfg.tolerance, cfg.tolerance, n)
    score = lambda r: r.inlier_rmse + vox * (1 - r.fitness)

    inits = []  # about the joint box centre, the origin here ("centroid": onto the centroid)
    for a in 2 * np.pi * np.arange(cfg.yaw_candidates) / cfg.yaw_candidates:
        m = np.eye(4)
        m[:3, :3] = axis_angle_to_matrix(up * a)
        if cfg.yaw_pivot == "centroid":
            m[:3, 3] = dst.mean(0) - m[:3, :3] @ src.mean(0)
        inits.append(m)
    moved = [src @ m[:3, :3].T + m[:3, 3] for m in inits]
    ranks = np.argsort([trimmed_chamfer(x, dst, cfg.trim, cfg.prescore_points) for x in moved])
    src_d, dst_d = cloud(src).voxel_down_sample(vox), cloud(dst).voxel_down_sample(vox)
    radius = cfg.coarse_distance * vox
    seeds = [
        reg.registration_icp(
            src_d, dst_d, radius, inits[i], p2p, crit(max(10, cfg.iterations // 4))
        )
        for i in ranks[: cfg.top_k]
    ]
    best = min(seeds, key=score)
    coarse_it = max(10, cfg.iterations // 2)
    coarse = reg.registration_icp(src_d, dst_d, radius, best.transformation, p2p, crit(coarse_it))
    target_cloud = cloud(dst)
    target_cloud.normals = o3d.utility.Vector3dVector(np.asarray(target_normals, float))
    fine_src = src
    if cfg.fine_points is not None and len(src) > cfg.fine_points:
        fine_src = src[np.linspace(0, len(src) - 1, cfg.fine_points).astype(np.int64)]
    fine = reg.registration_icp(
        cloud(fine_src),
        target_cloud,
        cfg.fine_distance * vox,
        coarse.transformation,
        reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=cfg.tukey * vox)),
        crit(max(10, cfg.iterations - coarse_it)),
    )
    m = np.asarray(fine.transformation)
    rot = project_to_rotation(m[:3, :3])
    t = extent * m[:3, 3] + centre - rot @ centre
    return RobustIcpResult(Sim3(1.0, rot, t), 0.0, fine.fitness, score(fine), "fine")


def open3d_icp_rotation(pred, gt, gt_diameter, max_distance=0.1, iterations=100) -> IcpRotation:
    """:func:`mirascene.evaluate.icp_rotation_error` with Open3D's point-to-point ICP."""
    import open3d as o3d

    from mirascene.geometry.transforms import rotation_angle

    reg = o3d.pipelines.registration
    d = max(float(gt_diameter), 1e-12)
    cloud = lambda x: o3d.geometry.PointCloud(o3d.utility.Vector3dVector((x - x.mean(0)) / d))
    res = reg.registration_icp(
        cloud(pred),
        cloud(gt),
        max_distance,
        np.eye(4),
        reg.TransformationEstimationPointToPoint(),
        reg.ICPConvergenceCriteria(max_iteration=iterations),
    )
    valid = res.fitness > 1e-4
    rot = np.asarray(res.transformation)[:3, :3]
    deg = float(np.degrees(rotation_angle(np.eye(3), rot))) if valid else float("nan")
    return IcpRotation(deg, float(res.fitness), bool(valid))


def _time_assignments(pairs) -> dict:
    """Seconds of the EMD's assignments of ``pairs`` by the auction kernel and by
    ``scipy.optimize.linear_sum_assignment``, on the same costs, and their EMDs' difference."""
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    from mirascene.evaluate import grid

    costs = [cdist(a, b) for a, b in pairs]
    t0 = time.perf_counter()
    fast = [grid.kernels().assignment(c) for c in costs]
    t1 = time.perf_counter()
    exact = [linear_sum_assignment(c)[1] for c in costs]
    t2 = time.perf_counter()
    diff = [abs(c[np.arange(len(c)), f].mean() - c[np.arange(len(c)), e].mean())
            for c, f, e in zip(costs, fast, exact)]  # fmt: skip
    return {
        "pairs": len(costs),
        "auction_s": t1 - t0,
        "scipy_s": t2 - t1,
        "ratio_auction_over_scipy": (t1 - t0) / (t2 - t1),
        "max_abs_emd_diff": float(max(diff, default=0.0)),
    }


def _agreement(ours, peer) -> dict:
    """Per metric: the largest and mean ``|ours - peer|`` over all objects, and the share
    within ``TOLERANCE``."""
    diff = {}
    for m in METRICS:
        a = np.array([getattr(o, m) for r in ours for o in r.objects])
        b = np.array([getattr(o, m) for r in peer for o in r.objects])
        both = np.isfinite(a) & np.isfinite(b)
        d = np.abs(a[both] - b[both])
        diff[m] = {
            "max_abs_diff": float(d.max()) if len(d) else 0.0,
            "mean_abs_diff": float(d.mean()) if len(d) else 0.0,
            "within_tolerance": float((d <= TOLERANCE[m] + 1e-12).mean()) if len(d) else 1.0,
            "tolerance": TOLERANCE[m],
            "nan_mismatch": int((np.isfinite(a) != np.isfinite(b)).sum()),
            "mean_ours": float(np.nanmean(a)),
            "mean_peer": float(np.nanmean(b)),
        }
    return diff


def main() -> None:
    from contextlib import nullcontext
    from unittest import mock

    import open3d as o3d

    from mirascene.evaluate import alignment, grid

    config = EvaluationConfig(samples=ARGS.samples)
    scenes = make_scenes(ARGS.scenes, ARGS.objects, ARGS.seed)
    open3d_icp = {"align": open3d_robust_icp, "rotation_error": open3d_icp_rotation}
    sides = {  # name: (evaluate_scene's alignment primitives, numba kernels on)
        "ours": ({}, True),
        "open3d": (open3d_icp, False),
        "open3d_grid_metrics": (open3d_icp, True),
        "ours_without_numba": ({}, False),
    }
    seconds = {k: [] for k in sides}
    results = {k: [] for k in sides}
    evaluate_scene(*scenes[0][1::-1], *scenes[0][2:], index=0, config=config)  # load kernels
    pairs = []  # the EMD's point sets on the ours side, to time the two assignments on

    def capture(a, b):
        pairs.append((a, b))
        return earth_movers_distance(a, b)

    for j, (gt, pred, camera, c2w) in enumerate(scenes):
        for side, (kw, kernels) in sides.items():
            off = mock.patch.object(grid, "have_numba", lambda: False)
            emd = mock.patch.object(alignment, "earth_movers_distance", capture)
            with nullcontext() if kernels else off, emd if side == "ours" else nullcontext():
                t0 = time.perf_counter()
                r = evaluate_scene(pred, gt, camera, c2w, index=j, config=config, **kw)
                seconds[side].append(time.perf_counter() - t0)
            results[side].append(r)
    assignment = _time_assignments(pairs)
    diff = _agreement(results["ours"], results["open3d"])
    same = _agreement(results["ours"], results["ours_without_numba"])
    timing = {
        k: {"mean_s": float(np.mean(v)), "min_s": float(np.min(v)), "max_s": float(np.max(v))}
        for k, v in seconds.items()
    }
    mean = {k: v["mean_s"] for k, v in timing.items()}
    result = {
        "benchmark": "evaluate",
        "machine": common.machine(ARGS.threads, open3d=o3d.__version__),
        "scenes": ARGS.scenes,
        "objects_per_scene": ARGS.objects,
        "samples": config.samples,
        "emd_samples": config.emd_samples,
        "image": [518, 518],
        "seconds_per_scene": timing,
        "ratio_ours_over_open3d": mean["ours"] / mean["open3d"],
        "ratio_ours_over_open3d_grid_metrics": mean["ours"] / mean["open3d_grid_metrics"],
        "ratio_ours_over_ours_without_numba": mean["ours"] / mean["ours_without_numba"],
        "at_cap": {  # placed objects clipped at a cap (EvaluationConfig.clip_to_caps)
            m: sum(getattr(o, m) >= cap for r in results["ours"] for o in r.objects if o.placed)
            for m, cap in config.worst().items()
            if m not in ("fscore", "iou_3d", "iou_2d")
        },
        "placed": {
            k: f"{sum(r.placed for r in v)}/{sum(len(r.objects) for r in v)}"
            for k, v in results.items()
        },
        "assignment": assignment,
        "metrics": diff,
        "metrics_vs_without_numba": same,
        "agree": all(
            v["within_tolerance"] == 1.0 and v["nan_mismatch"] == 0 for v in diff.values()
        ),
    }
    common.write_json(ARGS.out, result)
    print(f"| side | s / {ARGS.objects}-object scene (mean) | min | max | ours / side |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for k, v in timing.items():
        print(
            f"| {k} | {v['mean_s']:.2f} | {v['min_s']:.2f} | {v['max_s']:.2f} "
            f"| {mean['ours'] / v['mean_s']:.2f} |"
        )
    print()
    print("| metric | mean (ours) | mean (open3d) | max abs diff | tolerance | within "
          "| max abs diff to ours_without_numba |")  # fmt: skip
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for m, v in diff.items():
        print(
            f"| {m} | {v['mean_ours']:.5g} | {v['mean_peer']:.5g} | {v['max_abs_diff']:.2e} "
            f"| {v['tolerance']:g} | {100 * v['within_tolerance']:.0f}% "
            f"| {same[m]['max_abs_diff']:.1e} |"
        )
    ratio, placed = result["ratio_ours_over_open3d"], result["placed"]["ours"]
    print(f"\nratio ours / open3d: {ratio:.2f}; objects placed: {placed}")
    print(f"ratio ours / open3d_grid_metrics: {result['ratio_ours_over_open3d_grid_metrics']:.2f}")
    print(f"ratio ours / ours_without_numba: {result['ratio_ours_over_ours_without_numba']:.2f}")
    print(f"placed objects at a cap (ours): {result['at_cap']}")
    a = assignment
    print(
        f"EMD assignments ({a['pairs']} of {config.emd_samples} points): "
        f"auction {a['auction_s']:.3f} s, scipy {a['scipy_s']:.3f} s "
        f"(ratio {a['ratio_auction_over_scipy']:.2f}), max |EMD diff| {a['max_abs_emd_diff']:.1e}"
    )
    print(f"agree: {result['agree']}; wrote {ARGS.out}")


if __name__ == "__main__":
    main()
