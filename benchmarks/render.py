"""Ray-cast renderer: views per second against Open3D's RaycastingScene, and their agreement.

Four conditions (single-object views and 5-object scenes, at 256 x 256 and 518 x 518), the same
random posed meshes (displaced icospheres, ~20k faces each by default) and the same pixel-centre
rays for every side, measured side by side in one run:

- ``render``: the full :func:`mirascene.render.render` (rgb, depth, instance, amodal masks,
  CCMs, normals); ``depth``: :func:`mirascene.render.render_depth` (depth + instance only);
  each with the ``combined`` strategy (one camera-frame Embree scene per view) and the
  ``instanced`` one (per-mesh canonical Embree scenes, cached on the meshes);
- meshes ``fresh`` (new meshes in every view: every Embree scene is built in the timed call)
  or ``reused`` (the same assets under new poses in every view, as a data engine rendering
  many views per asset; only ``instanced`` and the amodal casts profit);
- ``open3d depth``: a fresh ``o3d.t.geometry.RaycastingScene`` per view on the posed meshes,
  ``cast_rays`` on the same rays, depth from ``t_hit`` and instance from ``geometry_ids``.

Agreement over all views: pixels whose hit/miss or instance differs between our depth-only
casts and Open3D, and the largest depth difference where they agree. Timed per view after one
untimed warm-up view, median reported. ``--threads`` pins the BLAS / OpenMP variables before
NumPy loads, Open3D's ``nthreads`` and the process's CPU affinity (Linux), so every side
(Embree's BVH builders included) gets the same cores.

Writes ``benchmarks/results/render.json`` and prints Markdown tables.

    python benchmarks/render.py [--views 20] [--subdivisions 5] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import sys

import common


def parse_args(argv=None) -> argparse.Namespace:
    p = common.parser(__doc__, "render")
    p.add_argument("--views", type=int, default=20, help="timed views per condition")
    p.add_argument("--subdivisions", type=int, default=5, help="icosphere level (5: 20480 faces)")
    return p.parse_args(argv)


ARGS = parse_args()
common.pin_threads(ARGS.threads)
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, set(sorted(os.sched_getaffinity(0))[: ARGS.threads]))

import time

import numpy as np

from mirascene.assets.types import PosedObject
from mirascene.geometry.transforms import random_rotation
from mirascene.geometry.types import PinholeCamera, Sim3
from mirascene.render import camera_rays, render, render_depth
from mirascene.vis.tables import markdown_table

CONDITIONS = (("single", 1, 256), ("single", 1, 518), ("scene", 5, 256), ("scene", 5, 518))
FOV = np.deg2rad(50.0)


def blob(rng: np.random.Generator, subdivisions: int):
    """A displaced, anisotropic icosphere normalised into the canonical cube."""
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = mesh.vertices
    bumps = sum(
        a * np.sin(v @ rng.normal(size=3) * f + rng.uniform(0, 6))
        for a, f in ((0.15, 2.0), (0.05, 6.0))
    )
    v = v * (1 + bumps)[:, None] * rng.uniform(0.4, 1.0, size=3)
    v -= (v.min(0) + v.max(0)) / 2
    return trimesh.Trimesh(v / np.ptp(v, axis=0).max(), mesh.faces, process=False)


def make_views(rng, objects: int, count: int, reuse: bool) -> list[list[PosedObject]]:
    """``count`` views of ``objects`` meshes (the same ones in every view with ``reuse``); a
    single object fills about half the image."""
    views, assets = [], [blob(rng, ARGS.subdivisions) for _ in range(objects)]
    tan = np.tan(FOV / 2)
    for _ in range(count):
        posed = []
        for k in range(objects):
            d = rng.uniform(1.6, 2.0) if objects == 1 else rng.uniform(3.0, 6.0)
            xy = np.zeros(2) if objects == 1 else rng.uniform(-0.6, 0.6, size=2) * d * tan
            pose = Sim3(rng.uniform(0.9, 1.1), random_rotation(rng), [*xy, -d])
            mesh = assets[k] if reuse else blob(rng, ARGS.subdivisions)
            posed.append(PosedObject(mesh, pose))
        views.append(posed)
    return views


def open3d_depth(o3d, objects, rays, dirs_z, camera):
    scene = o3d.t.geometry.RaycastingScene()
    for obj in objects:
        v = obj.pose.apply(np.asarray(obj.mesh.vertices)).astype(np.float32)
        scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(obj.mesh.faces.astype(np.uint32)))
    out = scene.cast_rays(rays, nthreads=ARGS.threads)
    t = out["t_hit"].numpy()
    hit = np.isfinite(t)
    depth = np.where(hit, t * dirs_z, 0.0).astype(np.float32)
    ids = out["geometry_ids"].numpy().astype(np.int64)
    instance = np.where(hit, ids, -1).astype(np.int32)
    shape = (camera.height, camera.width)
    return depth.reshape(shape), instance.reshape(shape)


def timed(fn, views) -> tuple[list, float]:
    """Median seconds of ``fn`` over ``views[1:]``; ``views[0]`` is an untimed warm-up."""
    fn(views[0])
    outs, times = [], []
    for v in views[1:]:
        t0 = time.perf_counter()
        outs.append(fn(v))
        times.append(time.perf_counter() - t0)
    return outs, float(np.median(times))


def agreement(ours, peer) -> tuple[int, float]:
    """Pixels whose hit/miss or instance differ; max depth difference elsewhere."""
    differ, max_dd = 0, 0.0
    for a, (depth, instance) in zip(ours, peer):
        bad = (a.instance != instance) | ((a.depth > 0) != (depth > 0))
        same = ~bad & (depth > 0)
        differ += int(bad.sum())
        if same.any():
            max_dd = max(max_dd, float(np.abs(a.depth[same] - depth[same]).max()))
    return differ, max_dd


def run_condition(o3d, label: str, objects: int, size: int, seed: int) -> list[dict]:
    camera = PinholeCamera.from_fov(FOV, size, size)
    # every method gets its own copies of the same meshes, so that "fresh" stays fresh
    views = lambda reuse: make_views(np.random.default_rng(seed), objects, ARGS.views + 1, reuse)
    origins, dirs = camera_rays(camera)
    rays = o3d.core.Tensor(np.concatenate([origins, dirs], 1).astype(np.float32))
    dz = (-dirs[:, 2]).astype(np.float32)
    peers = {}
    for strategy in ("combined", "instanced"):
        for meshes in ("fresh", "reused"):
            if strategy == "combined" and meshes == "reused":
                continue
            full = lambda v, s=strategy: render(v, camera, strategy=s)
            depth = lambda v, s=strategy: render_depth(v, camera, strategy=s)
            peers[f"render {strategy}", meshes] = (full, views(meshes == "reused"))
            peers[f"depth {strategy}", meshes] = (depth, views(meshes == "reused"))
    o3d_fn = lambda v: open3d_depth(o3d, v, rays, dz, camera)
    peers["open3d depth", "fresh"] = (o3d_fn, views(False))
    results = {key: timed(fn, views) for key, (fn, views) in peers.items()}
    peer = results["open3d depth", "fresh"][0]
    base = results["open3d depth", "fresh"][1]
    rows = []
    for (method, meshes), (outs, t) in results.items():
        row = {
            "condition": f"{label} {size}x{size}",
            "objects": objects,
            "size": size,
            "faces_per_object": len(peers[method, meshes][1][0][0].mesh.faces),
            "method": method,
            "meshes": meshes,
            "median_ms": 1e3 * t,
            "views_per_s": 1.0 / t,
            "time_vs_open3d": t / base,
            "pixels_total": ARGS.views * size * size,
        }
        if method.startswith("depth") and meshes == "fresh":
            row["pixels_differ_vs_open3d"], row["max_depth_diff_vs_open3d"] = agreement(outs, peer)
        rows.append(row)
    return rows


def table(rows) -> str:
    cols = (
        ("condition", "condition", "{}"),
        ("method", "method", "{}"),
        ("meshes", "meshes", "{}"),
        ("median_ms", "ms / view", "{:.1f}"),
        ("views_per_s", "views / s", "{:.1f}"),
        ("time_vs_open3d", "time / open3d", "{:.2f}"),
    )
    return markdown_table(rows, cols)


def main() -> int:
    try:
        import open3d as o3d
    except ImportError as err:
        print(
            f"benchmarks/render.py needs the bench extra (pip install -e '.[bench]'): {err}",
            file=sys.stderr,
        )
        return 1
    import trimesh

    rows = []
    for i, (label, objects, size) in enumerate(CONDITIONS):
        rows += run_condition(o3d, label, objects, size, ARGS.seed + i)
    agree = [r for r in rows if "pixels_differ_vs_open3d" in r]
    result = {
        "benchmark": "render",
        "machine": common.machine(
            ARGS.threads, open3d=o3d.__version__, trimesh=trimesh.__version__
        ),
        "settings": {
            "views": ARGS.views,
            "subdivisions": ARGS.subdivisions,
            "fov_x_deg": float(np.rad2deg(FOV)),
            "seed": ARGS.seed,
        },
        "rows": rows,
    }
    common.write_json(ARGS.out, result)
    print(
        f"## Ray-cast renderer vs Open3D RaycastingScene ({ARGS.views} views per condition, "
        f"{rows[0]['faces_per_object']} faces per object, {ARGS.threads} thread)\n"
    )
    print(table(rows))
    print("\n## Agreement of depth + instance with Open3D (all views, fresh meshes)\n")
    print("| condition | method | pixels differing (hit/miss or instance) | max depth diff |")
    print("|---|---|---|---|")
    for a in agree:
        print(
            f"| {a['condition']} | {a['method']} | {a['pixels_differ_vs_open3d']} of "
            f"{a['pixels_total']} | {a['max_depth_diff_vs_open3d']:.2e} |"
        )
    print(f"\nwrote {ARGS.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
