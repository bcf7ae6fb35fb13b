"""Cameras and object layouts of the synthetic views (world frame Z-up, ground plane z = 0).

Object-level views put one canonical object at the world origin and a camera on a sphere
around it; scene-level views place several objects on the ground with random yaw and scale and
no interpenetration of their footprints, then aim a camera at the group. Everything here is
pure: it returns transforms, and the renderer does the rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mirascene.geometry.transforms import rotation_z
from mirascene.geometry.types import Sim3

WORLD_UP = np.array([0.0, 0.0, 1.0])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = WORLD_UP) -> Sim3:
    """The world-to-camera rigid transform of an OpenGL camera at ``eye`` looking at ``target``.

    With forward ``f = (target - eye) / |.|``, right ``r = f x up / |.|`` and camera up
    ``u = r x f``, the camera axes in world coordinates are ``[r, u, -f]`` (columns), so
    ``p_cam = [r, u, -f]^T (p_world - eye)``. ``up`` must not be parallel to ``f``.
    """
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    f = target - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    norm = np.linalg.norm(r)
    if norm < 1e-9:
        raise ValueError("look_at: the view direction is parallel to the up vector")
    r /= norm
    u = np.cross(r, f)
    rot = np.stack([r, u, -f], axis=0)  # rows: camera axes in world coordinates
    return Sim3(1.0, rot, -rot @ eye)


def orbit_eye(target: np.ndarray, azimuth: float, elevation: float, distance: float) -> np.ndarray:
    """``target + distance (cos e cos a, cos e sin a, sin e)`` (radians, Z-up)."""
    ce = np.cos(elevation)
    offset = np.array([ce * np.cos(azimuth), ce * np.sin(azimuth), np.sin(elevation)])
    return np.asarray(target, float) + distance * offset


def fitting_distance(radius: float, fov_x: float, aspect: float = 1.0) -> float:
    """Distance at which a sphere of ``radius`` just fits the narrower field of view:
    ``radius / sin(fov / 2)`` with ``tan(fov_y / 2) = tan(fov_x / 2) / aspect``."""
    fov_y = 2 * np.arctan(np.tan(fov_x / 2) / aspect)
    return float(radius / np.sin(min(fov_x, fov_y) / 2))


@dataclass(frozen=True)
class Placement:
    """One object on the ground: ``p_world = s Rz(yaw) p_can + t``."""

    scale: float
    yaw: float
    translation: np.ndarray
    footprint: float
    """Radius of the disc that holds the object's footprint on the ground."""

    @property
    def pose(self) -> Sim3:
        return Sim3(self.scale, rotation_z(self.yaw), self.translation)


def place_on_ground(
    rng: np.random.Generator,
    bounds: Sequence[np.ndarray],
    size_range: tuple[float, float],
    gap: float = 0.05,
    tries: int = 200,
) -> list[Placement]:
    """Non-overlapping placements of objects with canonical ``bounds`` (each ``(2, 3)``).

    Each object gets a log-uniform longest side in ``size_range`` (so ``s = size / extent``), a
    uniform yaw and a position in a disc that grows until every footprint disc (radius
    ``s |xy half-diagonal|``) keeps ``gap`` from the others; its lowest point rests on z = 0.
    Footprint discs bound the objects under any yaw, so the objects never interpenetrate.
    """
    specs = []
    for b in bounds:
        b = np.asarray(b, float)
        size = float(np.exp(rng.uniform(*np.log(size_range))))
        s = size / float((b[1] - b[0]).max())
        xy = np.abs(b[:, :2]).max(0)  # furthest footprint corner from the canonical z axis
        specs.append((s, float(np.linalg.norm(xy)) * s, -s * b[0, 2]))
    radius = np.sqrt(sum(r * r for _, r, _ in specs)) * 1.5 + 1e-6
    placed: list[Placement] = []
    for s, r, z in specs:
        for attempt in range(tries):
            rho = radius * (1.1 ** (attempt // 20))  # widen the region after repeated misses
            ang, dist = rng.uniform(0, 2 * np.pi), rho * np.sqrt(rng.random())
            xy = dist * np.array([np.cos(ang), np.sin(ang)])
            if all(np.linalg.norm(xy - p.translation[:2]) >= r + p.footprint + gap for p in placed):
                break
        else:  # pragma: no cover - the region grows geometrically, so this is not reached
            raise RuntimeError("could not place objects without overlap")
        placed.append(Placement(s, float(rng.uniform(0, 2 * np.pi)), np.array([*xy, z]), r))
    return placed


def group_sphere(placements: Sequence[Placement], heights: Sequence[float]) -> tuple:
    """Centre and radius of a sphere holding every placed object (footprint disc times its
    height)."""
    centres = np.array([[*p.translation[:2], h / 2] for p, h in zip(placements, heights)])
    centre = centres.mean(0)
    radius = max(
        float(np.linalg.norm(c[:2] - centre[:2])) + np.hypot(p.footprint, h / 2)
        for c, p, h in zip(centres, placements, heights)
    )
    return centre, radius


def compose(world_to_camera: Sim3, object_to_world: Sim3) -> Sim3:
    """``T_cam = T_wc o T_obj``: the canonical-to-camera transform."""
    r = world_to_camera.rotation @ object_to_world.rotation
    t = world_to_camera.rotation @ object_to_world.translation + world_to_camera.translation
    return Sim3(world_to_camera.scale * object_to_world.scale, r, world_to_camera.scale * t)


__all__ = [
    "WORLD_UP",
    "Placement",
    "compose",
    "fitting_distance",
    "group_sphere",
    "look_at",
    "orbit_eye",
    "place_on_ground",
]
