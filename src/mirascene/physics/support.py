"""Gravity and support: which object rests on what, upright, in contact.

Heights are signed distances to the floor, ``h(x) = n . x + d`` (positive on the camera's side).
Objects are visited from the lowest up. Object ``k`` (height ``H_k`` along ``n``, lowest vertex
``h_k``) rests on

- the floor, when ``h_k < contact_tolerance H_k`` (a sunk object, ``h_k < 0``, always does);
- else on the object ``j`` below it that it would touch first when lowered along ``-n``, when
  that gap is below ``contact_tolerance H_k`` (:func:`mirascene.physics.solids.first_change`);
- else on nothing (it stays where it is: a shelf or a wall may hold it).

A supported object is turned upright (canonical ``+Z`` to ``n``) when its tilt
``angle(R e_z, n)`` is at most ``max_upright_deg``: refitted to its inlier correspondences with
the up direction fixed (:func:`mirascene.geometry.joint.fit_given_up`, rotation ``R_n Rz(theta)``)
and kept when the inliers' RMS residual grows by at most ``max_residual_increase`` of the fit's
threshold; without correspondences it is rotated by the smallest rotation about its centre.
Then it is moved along ``n`` by minus its gap: onto the floor exactly (``h_k = 0``), onto an
object by the gap that rays cast along ``n`` between the two meshes measure
(:func:`mirascene.physics.solids.ray_gap`; the voxel contact, up to two voxels short, where
the rays find none that agrees with it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mirascene.geometry.joint import fit_given_up
from mirascene.geometry.transforms import rotation_angle, rotation_between, rotation_z
from mirascene.geometry.types import Sim3
from mirascene.physics.config import SupportConfig
from mirascene.physics.solids import Solid, first_change, lowest, moved, ray_gap, separated
from mirascene.physics.types import FLOOR, Floor, PhysicsObject

_EZ = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True, eq=False)
class Settled:
    """One object after :func:`settle`."""

    pose: Sim3
    support: str | None
    """``floor``, ``object_NNN`` or None."""
    gap: float
    """Signed gap to the support before settling (0 without support)."""
    upright: bool


def height_along(solid: Solid, pose: Sim3, normal: np.ndarray) -> float:
    """Extent of the posed mesh along ``normal``."""
    h = pose.apply(solid.vertices) @ normal
    return float(h.max() - h.min())


def tilt_deg(pose: Sim3, normal: np.ndarray) -> float:
    """Angle in degrees between the object's up ``R e_z`` and ``normal``."""
    c = float(np.clip(pose.rotation[:, 2] @ normal, -1.0, 1.0))
    return float(np.degrees(np.arccos(c)))


def make_upright(obj: PhysicsObject, solid: Solid, pose: Sim3, normal: np.ndarray, cfg):
    """``(pose, changed)``: ``pose`` turned upright (module docstring) or as it was."""
    if tilt_deg(pose, normal) > cfg.max_upright_deg:
        return pose, False
    up = rotation_between(_EZ, normal)
    if obj.canonical is not None and obj.camera is not None and len(obj.canonical) >= 3:
        src, dst = np.asarray(obj.canonical, float), np.asarray(obj.camera, float)
        delta = obj.threshold if obj.threshold > 0 else 1.0
        f = fit_given_up(src, dst, up, delta)
        new = Sim3(max(f.scale, 1e-9), up @ rotation_z(f.angle), f.translation)
        before = _rms(pose, src, dst)
        if _rms(new, src, dst) - before > cfg.max_residual_increase * delta:
            return pose, False
        return new, True
    turn = rotation_between(pose.rotation[:, 2], normal)
    centre = pose.apply(0.5 * (solid.vertices.min(0) + solid.vertices.max(0)))
    return Sim3(pose.scale, turn @ pose.rotation, turn @ (pose.translation - centre) + centre), True


def settle(
    objects: Sequence[PhysicsObject | None],
    solids: Sequence[Solid | None],
    floor: Floor,
    config: SupportConfig | None = None,
) -> list[Settled | None]:
    """Support, upright and contact for every object (module docstring); None entries (objects
    not placed) stay None. Without a floor (``floor.ok`` False) nothing moves."""
    cfg = config or SupportConfig()
    out: list[Settled | None] = [
        None if o is None else Settled(o.pose, None, 0.0, False) for o in objects
    ]
    if not floor.ok:
        return out
    n, d = np.asarray(floor.normal), floor.offset
    poses = {k: o.pose for k, o in enumerate(objects) if o is not None}
    order = sorted(poses, key=lambda k: lowest(solids[k], poses[k], n, d))
    done: list[int] = []
    for k in order:
        pose = poses[k]
        support, gap = _support(k, pose, solids, poses, done, n, d, cfg)
        upright = False
        if support is not None:
            pose, upright = make_upright(objects[k], solids[k], pose, n, cfg)
            if upright:  # the refit moves the object: its gap is measured again
                _, gap_now = _support(k, pose, solids, poses, done, n, d, cfg, support)
            else:
                gap_now = gap
            if gap_now is not None:
                pose = moved(pose, -gap_now * n)
        poses[k] = pose
        done.append(k)
        out[k] = Settled(pose, support, float(gap or 0.0), upright)
    return out


def _support(k, pose, solids, poses, done, n, d, cfg, only: str | None = None):
    """``(support, gap)`` of object ``k`` at ``pose`` among the floor and the settled objects
    ``done`` (``only``: that support alone); ``(None, None)`` when unsupported."""
    solid = solids[k]
    h_floor = lowest(solid, pose, n, d)
    tol = cfg.contact_tolerance * max(height_along(solid, pose, n), 1e-9)
    if only == FLOOR or (only is None and h_floor < tol):
        return FLOOR, h_floor
    best = (None, None)
    for j in done:
        name = f"object_{j:03d}"
        if only is not None and name != only:
            continue
        if lowest(solids[j], poses[j], n, d) >= h_floor:  # j is not below k
            continue
        step = max(pose.scale / solid.resolution, 1e-6)
        if separated(solid, pose, solids[j], poses[j]):
            t = first_change(solid, pose, solids[j], poses[j], -n, tol, step)
            gap = None if t is None else _exact_gap(solid, pose, solids[j], poses[j], n, t, step)
        else:
            t = first_change(solid, pose, solids[j], poses[j], n, tol, step)
            if t is not None:  # out by t: then down onto it by what the meshes leave
                up = moved(pose, t * n)
                t -= _exact_gap(solid, up, solids[j], poses[j], n, 0.0, step)
            gap = None if t is None else -t
        if gap is not None and (best[1] is None or gap < best[1]):
            best = (name, gap)
    if best[0] is None and only is None and h_floor < 0:
        return FLOOR, h_floor
    return best


def _exact_gap(solid, pose, below, pose_below, n, t: float, step: float) -> float:
    """The gap down onto ``below`` from the meshes (:func:`mirascene.physics.solids.ray_gap`)
    where it agrees with the voxel contact ``t`` (which stops up to two voxels early, the
    grown grid), else ``t``."""
    exact = ray_gap(solid, pose, below, pose_below, -n)
    if exact is None or not t - step <= exact <= t + 3 * step:
        return t
    return exact


def _rms(pose: Sim3, src: np.ndarray, dst: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((pose.apply(src) - dst) ** 2, axis=1))))


def rotation_change_deg(a: Sim3, b: Sim3) -> float:
    """Angle between the rotations of two poses, degrees."""
    return float(np.degrees(rotation_angle(a.rotation, b.rotation)))


__all__ = ["Settled", "height_along", "make_upright", "rotation_change_deg", "settle", "tilt_deg"]
