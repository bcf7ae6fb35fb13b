"""No interpenetration: the smallest adjustments that part overlapping objects.

A pair ``(a, b)`` overlaps when its shared volume (:func:`mirascene.physics.solids.overlap_volume`)
exceeds ``max_overlap`` of the smaller one. It is parted by translation first: for each of
``directions`` unit directions ``u`` (in the floor plane when there is a floor, so that
supported objects stay in contact; spread over the sphere otherwise) the relative distance
``D(u)`` that ``a`` must move along ``u`` away from ``b`` is found by
:func:`mirascene.physics.solids.first_change`. The move is shared so that both objects' visible
pixels move alike: with ``c_a(u)``, ``c_b(u)`` the mean image motion (pixels per unit length)
of each object's visible points moved along ``u``, ``a`` moves ``w D u`` and ``b`` moves
``-(1 - w) D u`` with ``w = c_b / (c_a + c_b)``, and the ``u`` of least image motion
``c_a c_b D / (c_a + c_b)`` wins. When no direction parts the pair within ``max_translation``
of the larger object's size, the object whose scaling moves its pixels less is shrunk about
its lowest point (its contact with the floor) by the largest factor in ``[min_scale, 1]`` that
parts them (scale last). Passes over all pairs repeat up to ``rounds`` times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mirascene.geometry.camera import project_points
from mirascene.geometry.types import Sim3
from mirascene.physics.config import PenetrationConfig
from mirascene.physics.floor import floor_basis
from mirascene.physics.solids import Solid, first_change, moved, overlap_volume, separated
from mirascene.physics.types import Floor


@dataclass(frozen=True, eq=False)
class Parted:
    """The poses after :func:`resolve_overlaps` and what is left."""

    poses: tuple[Sim3 | None, ...]
    overlap: tuple[float, ...]
    """Per object: the largest overlap left with another, as a fraction of the smaller one."""
    moves: int
    """Pairs parted by translation."""
    scalings: int
    """Pairs parted (or eased) by scaling."""


def pair_overlap(a: Solid, pa: Sim3, b: Solid, pb: Sim3) -> float:
    """Shared volume over the smaller object's volume."""
    return overlap_volume(a, pa, b, pb) / max(min(a.volume(pa), b.volume(pb)), 1e-30)


def directions(floor: Floor | None, count: int) -> np.ndarray:
    """``(count, 3)`` unit directions: evenly spaced in the floor plane, or a Fibonacci sphere
    without a floor."""
    if floor is not None and floor.ok:
        b = floor_basis(np.asarray(floor.normal))
        phi = 2 * np.pi * np.arange(count) / count
        return np.cos(phi)[:, None] * b[:, 0] + np.sin(phi)[:, None] * b[:, 1]
    i = np.arange(count) + 0.5
    z = 1 - 2 * i / count
    r = np.sqrt(1 - z * z)
    a = np.pi * (1 + 5**0.5) * i
    return np.stack([r * np.cos(a), r * np.sin(a), z], axis=1)


def image_motion(points: np.ndarray, K: np.ndarray, shifts: np.ndarray, eps: float) -> np.ndarray:
    """``(D,)`` mean pixel motion per unit length of ``(M, 3)`` points moved by ``eps`` along
    each of ``(D, 3)`` unit ``shifts``."""
    if len(points) == 0:
        return np.ones(len(shifts))
    uv0 = project_points(points, K).uv
    moved_pts = points[None] + eps * shifts[:, None, :]
    uv = project_points(moved_pts, K).uv
    return np.linalg.norm(uv - uv0[None], axis=-1).mean(axis=1) / eps


def resolve_overlaps(
    solids: Sequence[Solid | None],
    poses: Sequence[Sim3 | None],
    visible: Sequence[np.ndarray],
    K: np.ndarray,
    floor: Floor | None,
    config: PenetrationConfig | None = None,
) -> Parted:
    """Part every overlapping pair (module docstring). ``visible[k]`` holds object ``k``'s
    ``(M_k, 3)`` visible camera points (its mask pixels' PCM), ``K`` the ``(3, 3)``
    intrinsics; None entries are objects not placed."""
    cfg = config or PenetrationConfig()
    poses = list(poses)
    live = [k for k, p in enumerate(poses) if p is not None and solids[k] is not None]
    dirs = directions(floor, cfg.directions)
    moves = scalings = 0
    for _ in range(cfg.rounds):
        changed = False
        for i, a in enumerate(live):
            for b in live[i + 1 :]:
                sa, sb = solids[a], solids[b]
                if pair_overlap(sa, poses[a], sb, poses[b]) <= cfg.max_overlap:
                    continue
                shift = _translation(a, b, solids, poses, visible, K, dirs, cfg)
                if shift is not None:
                    poses[a] = moved(poses[a], shift[0])
                    poses[b] = moved(poses[b], shift[1])
                    moves += 1
                else:
                    poses[a], poses[b] = _shrink(a, b, solids, poses, visible, K, floor, cfg)
                    scalings += 1
                changed = True
        if not changed:
            break
    left = [0.0] * len(poses)
    for i, a in enumerate(live):
        for b in live[i + 1 :]:
            o = pair_overlap(solids[a], poses[a], solids[b], poses[b])
            left[a], left[b] = max(left[a], o), max(left[b], o)
    return Parted(tuple(poses), tuple(left), moves, scalings)


def _translation(a, b, solids, poses, visible, K, dirs, cfg):
    """``(shift_a, shift_b)`` parting ``a`` and ``b`` with the least image motion, or None."""
    sa, sb, pa, pb = solids[a], solids[b], poses[a], poses[b]
    size = max(pa.scale, pb.scale)
    step = min(pa.scale / sa.resolution, pb.scale / sb.resolution)
    eps = 0.01 * size
    ca = image_motion(np.asarray(visible[a]), K, dirs, eps)
    cb = image_motion(np.asarray(visible[b]), K, dirs, eps)
    best = None
    for u, c_a, c_b in zip(dirs, ca, cb):
        dist = first_change(sa, pa, sb, pb, u, cfg.max_translation * size, step)
        if dist is None:
            continue
        cost = c_a * c_b * dist / max(c_a + c_b, 1e-12)
        if best is None or cost < best[0]:
            w = c_b / max(c_a + c_b, 1e-12)
            best = (cost, w * dist * u, -(1 - w) * dist * u)
    if best is None:
        return None
    # the shared move is one relative move: check it parts the pair, else move ``a`` alone
    _, sha, shb = best
    if separated(sa, moved(pa, sha), sb, moved(pb, shb)):
        return sha, shb
    return sha - shb, np.zeros(3)


def _shrink(a, b, solids, poses, visible, K, floor, cfg):
    """Poses of ``a`` and ``b`` with one of them shrunk (module docstring); the largest
    factor that parts them, ``min_scale`` when none does."""
    best = None
    for k, other in ((a, b), (b, a)):
        pivot = _pivot(solids[k], poses[k], floor)
        lo, hi = cfg.min_scale, 1.0
        if not separated(solids[k], _scaled(poses[k], lo, pivot), solids[other], poses[other]):
            factor = lo
        else:
            for _ in range(10):
                mid = 0.5 * (lo + hi)
                ok = separated(
                    solids[k], _scaled(poses[k], mid, pivot), solids[other], poses[other]
                )
                lo, hi = (lo, mid) if ok else (mid, hi)
            factor = lo
        pose = _scaled(poses[k], factor, pivot)
        pts = np.asarray(visible[k])
        motion = _motion(pts, poses[k], pose, K)
        if best is None or (factor, -motion) > (best[0], -best[1]):
            best = (factor, motion, k, pose)
    _, _, k, pose = best
    out = [poses[a], poses[b]]
    out[0 if k == a else 1] = pose
    return out[0], out[1]


def _pivot(solid: Solid, pose: Sim3, floor: Floor | None) -> np.ndarray:
    """The point a shrink keeps fixed: the lowest vertex's foot under the object's centre on
    the floor, else the object's centre."""
    v = pose.apply(solid.vertices)
    centre = 0.5 * (v.min(0) + v.max(0))
    if floor is None or not floor.ok:
        return centre
    n = np.asarray(floor.normal)
    h = floor.signed_distance(v).min()
    return centre - (floor.signed_distance(centre) - h) * n


def _scaled(pose: Sim3, factor: float, pivot: np.ndarray) -> Sim3:
    """``pose`` scaled by ``factor`` about the camera point ``pivot``."""
    return Sim3(pose.scale * factor, pose.rotation, pivot + factor * (pose.translation - pivot))


def _motion(points: np.ndarray, before: Sim3, after: Sim3, K: np.ndarray) -> float:
    if len(points) == 0:
        return 0.0
    moved_pts = after.apply(before.inverse().apply(points))
    uv0, uv1 = project_points(points, K).uv, project_points(moved_pts, K).uv
    return float(np.linalg.norm(uv1 - uv0, axis=1).mean())


__all__ = ["Parted", "directions", "image_motion", "pair_overlap", "resolve_overlaps"]
