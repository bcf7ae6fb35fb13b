"""The official release's evaluation behaviour, as an option of the protocol
(``mira-scene evaluate --protocol release``; docs/metrics.md, "The two protocols").

The release's evaluator (``eval_scripts/eval_scene.py`` and ``eval_scripts/utils/`` of
VAST-AI-Research/Mira-Scene) computes the same metric formulas as
:mod:`mirascene.evaluate.protocol` but differs in these steps, each an
:class:`~mirascene.evaluate.settings.EvaluationConfig` field
(:data:`~mirascene.evaluate.settings.RELEASE` holds their values):

- ``sampler = "release"``: trimesh's surface sampler, seeded per scene name, object and kind
  (:func:`release_seed`), so that prediction and ground truth get *different* streams;
  the points are rounded to float32 (the release moves them to torch float32).
- ``diameter_samples = 4096``: the GT diameter (ADD-S, ICP-Rot) is the largest pairwise
  distance of 4096 surface samples of their own stream, not that of the mesh's vertices.
- ``emd = "release"``: EMD on 1024 samples of their own streams, each set normalised
  isotropically (:func:`isotropic`: box centre at 0, longest side 2) and the prediction
  aligned by a plain point-to-point ICP from the identity (correspondences within 0.1,
  100 iterations), not the per-axis normalised, robust-ICP aligned samples of CD / FS.
- ``fine_normals = "estimated"``: the robust ICP's fine point-to-plane stage uses normals
  estimated by local PCA (30 neighbours within 3 voxels), not the GT's face normals.
- ``icp_spaces = "both"``: the robust ICP of CD / FS also runs with each cloud on its own
  box scaled into ``[-1, 1]`` (voxel and radii then absolute in that space) and keeps the
  better-scoring of the two (:func:`two_space_align`).
- ``layout_alignment = False``, ``box_points = "samples"``: 3D-IoU of the boxes of the posed
  surface samples, with no scene normalisation or alignment.
- ``pixel_rays = "corner"``: 2D-IoU rays through the pixels' top-left corners
  ``(j, i)`` instead of their centres ``(j + 0.5, i + 0.5)`` (:func:`corner_ray_camera`).
- ``clip_to_caps = False``: the raw values of placed objects.

The fine ICP's rotation update (Euler Z-Y-X composition of the point-to-plane step, as
Open3D's) is the same in both protocols (:mod:`mirascene.evaluate.icp`).
"""

from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np

from mirascene.evaluate.alignment import _per_axis, posed_samples
from mirascene.evaluate.icp import apply_rigid, icp_point_to_point
from mirascene.evaluate.metrics import (
    SurfaceSamples,
    bounding_box,
    earth_movers_distance,
    nearest_distances,
)
from mirascene.geometry.points import column_extent
from mirascene.geometry.types import PinholeCamera, Sim3

__all__ = [
    "corner_ray_camera",
    "isotropic",
    "make_sampler",
    "object_geometry",
    "release_emd",
    "release_samples",
    "release_seed",
    "two_space_align",
]

EMD_ICP_DISTANCE = 0.1
"""Correspondence radius of the release's EMD ICP, in the isotropic space (longest side 2)."""
EMD_ICP_ITERATIONS = 100
"""Iterations at most of the release's EMD ICP."""


def release_seed(seed: int, scene: str, index: int, kind: str) -> int:
    """The sampling seed of one point set: the first 4 bytes, little-endian unsigned, of the
    SHA-256 digest of ``"{seed}|{scene}|{index}|{kind}"`` (``kind``: ``pred``, ``gt``,
    ``pred_emd``, ``gt_emd``, ``gt_diameter``)."""
    digest = hashlib.sha256(f"{int(seed)}|{scene}|{int(index)}|{kind}".encode()).digest()
    return int.from_bytes(digest[:4], "little", signed=False)


def release_samples(obj, count: int, seed: int) -> SurfaceSamples:
    """``count`` samples of ``obj.mesh`` by ``trimesh.sample.sample_surface(..., seed=seed)``
    (area-weighted faces, a folded parallelogram draw), posed by ``obj.pose`` and rounded to
    float32; the vertices, drawn with ``default_rng(seed)``, where the mesh has no faces.
    Sampling the canonical mesh and posing equals sampling the posed mesh (a similarity keeps
    the area ratios and the barycentric draws), up to rounding."""
    import trimesh

    mesh = obj.mesh
    if len(mesh.faces) and float(mesh.area) > 0:
        points, face = trimesh.sample.sample_surface(mesh, int(count), seed=int(seed))
        normals = np.asarray(mesh.face_normals, dtype=np.float64)[face]
    else:
        v = np.asarray(mesh.vertices, dtype=np.float64)
        if len(v) == 0:
            raise ValueError("cannot sample a mesh without vertices")
        rng = np.random.default_rng(int(seed))
        points = v[rng.choice(len(v), size=int(count), replace=len(v) < int(count))]
        normals = np.zeros((int(count), 3))
    posed = obj.pose.apply(np.asarray(points, dtype=np.float64))
    return SurfaceSamples(
        posed.astype(np.float32).astype(np.float64), normals @ obj.pose.rotation.T
    )


def isotropic(points: np.ndarray) -> np.ndarray:
    """``(points - c) * 2 / L``: the box centre ``c`` at the origin and the box's longest side
    ``L`` scaled to 2 (the same factor on every axis)."""
    points = np.asarray(points, dtype=np.float64)
    lo, hi = column_extent(points)
    return (points - (lo + hi) / 2) * (2.0 / max(float((hi - lo).max()), 1e-8))


def release_emd(pred: np.ndarray, gt: np.ndarray, icp: bool = True) -> float:
    """The release's EMD of posed point sets ``(N, 3)``: both normalised by :func:`isotropic`,
    the prediction moved by a point-to-point ICP from the identity onto the GT, then the exact
    EMD (:func:`~mirascene.evaluate.metrics.earth_movers_distance`) of the first
    ``min(N, M)`` points of each (no ICP with ``icp`` False)."""
    p, g = isotropic(pred), isotropic(gt)
    if icp:
        p = apply_rigid(
            icp_point_to_point(p, g, EMD_ICP_DISTANCE, None, EMD_ICP_ITERATIONS).matrix, p
        )
    n = min(len(p), len(g))
    return float(earth_movers_distance(p[:n], g[:n]))


def two_space_align(align):
    """``align`` (called as ``align(source, target, up, normals, icp)``, a
    :func:`~mirascene.evaluate.robust_icp.robust_icp`) run in the release's two spaces, the
    better-scoring result kept (the first on a tie):

    1. as given: robust ICP works in the joint box of both clouds, longest side 1;
    2. each cloud on its own box, centre at 0 and longest side 2; the release's distances are
       absolute there, so the voxel (and every radius, a multiple of it) is divided by that
       space's joint longest side ``e`` and its score multiplied by ``e`` to compare. The
       transform back to the input is a similarity of scale ``s_target / s_source``.
    """

    def run(source, target, up, normals, icp):
        first = align(source, target, up, normals, icp)
        boxes = [bounding_box(x) for x in (source, target)]
        centre = [b.mean(0) for b in boxes]
        half = [max(float((b[1] - b[0]).max()) / 2, 1e-12) for b in boxes]
        src, dst = (source - centre[0]) / half[0], (target - centre[1]) / half[1]
        both = bounding_box(np.concatenate([src, dst]))
        e = max(float((both[1] - both[0]).max()), 1e-12)
        second = align(src, dst, up, normals, replace(icp, voxel=icp.voxel / e))
        if not e * second.score < first.score:
            return first
        t = second.transform  # x -> R (x - c_s) / h_s + t, then * h_t + c_t
        s = half[1] / half[0]
        shift = half[1] * t.translation + centre[1] - s * t.rotation @ centre[0]
        return replace(second, transform=Sim3(s, t.rotation, shift), score=e * second.score)

    return run


def corner_ray_camera(camera: PinholeCamera) -> PinholeCamera:
    """The camera whose pixel-centre rays are ``camera``'s rays through the pixel corners:
    the release casts pixel ``(i, j)`` along ``((j - cx) / fx, -(i - cy) / fy, -1)``, which is
    ``(j + 0.5 - cx') / fx`` with ``cx' = cx + 0.5`` (and ``cy' = cy + 0.5``)."""
    k = np.array(camera.intrinsics, dtype=np.float64)
    k[0, 2] += 0.5
    k[1, 2] += 0.5
    return PinholeCamera(k, camera.width, camera.height)


_SHARED_STREAM = {"pred": (), "gt": (), "gt_diameter": (1,), "pred_emd": (2,), "gt_emd": (2,)}
"""Extra seed words of each kind of point set with the shared sampler (prediction and GT of
one kind share a stream)."""


def make_sampler(cfg, scene: str, index: int):
    """``sample(obj, count, k, kind) -> SurfaceSamples`` of object ``k`` of the scene ``scene``
    with index ``index``: with ``cfg.sampler == "shared"``,
    :func:`~mirascene.evaluate.alignment.posed_samples` with ``default_rng([seed, index, k])``
    for both ``pred`` and ``gt`` (further words for the other kinds); with ``"release"``,
    :func:`release_samples` seeded by :func:`release_seed` of the scene name and ``kind``."""
    if cfg.sampler == "release":
        return lambda obj, count, k, kind: release_samples(
            obj, count, release_seed(cfg.seed, scene, k, kind)
        )
    return lambda obj, count, k, kind: posed_samples(
        obj, count, [cfg.seed, index, k, *_SHARED_STREAM[kind]]
    )


def object_geometry(p, g, frame, cfg, align, emd_pair=None):
    """``(cd, fscore, emd, stage)`` of one object pair as
    :func:`mirascene.evaluate.alignment.object_geometry`, with the release's options of
    ``cfg``: estimated fine-ICP normals (``fine_normals``), the two alignment spaces
    (``icp_spaces``) and, with ``emd == "release"``, :func:`release_emd` of ``emd_pair``
    (the two EMD sample sets, posed; the ICP skipped without ``object_alignment``)."""
    pn, _ = _per_axis(frame.apply(p.points))
    gn, normals = _per_axis(frame.apply(g.points), g.normals @ frame.rotation.T)
    if cfg.fine_normals == "estimated":
        normals = None
    run = two_space_align(align) if cfg.icp_spaces == "both" else align
    stage = "none"
    if cfg.object_alignment:
        res = run(pn, gn, frame.up, normals, cfg.icp)
        pn, stage = res.transform.apply(pn), res.stage
    nd = nearest_distances(pn, gn)
    if cfg.emd == "release":
        pe, ge = (frame.apply(s.points) for s in emd_pair)
        emd = release_emd(pe, ge, cfg.object_alignment)
    else:
        emd = float(earth_movers_distance(pn[: cfg.emd_samples], gn[: cfg.emd_samples]))
    return float(nd.chamfer()), float(nd.f_score(cfg.fscore_threshold)), emd, stage
