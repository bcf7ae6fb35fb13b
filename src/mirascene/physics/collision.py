"""Rigid bodies for the simulators: the floor frame, convex collision parts, mass and inertia.

The simulators want gravity along ``-z``: the *floor frame* has the floor ``z = 0`` and
``+z = n``; camera points map to it by ``p_f = B^T (p - c)`` with ``B = [e1, e2, n]``
(:func:`mirascene.physics.floor.floor_basis`) and ``c`` the floor's centre point.

Each object becomes a :class:`Body`: its posed mesh in the floor frame relative to its centre of
mass (the visual), convex collision parts (the convex hull when the object fills at least
``CONVEX_SHARE`` of it, else CoACD, Wei et al. SIGGRAPH 2022), a mass ``density x volume`` and
the inertia tensor about its centre of mass: those of the closed mesh (trimesh's exact
integrals) when it is one watertight body, else (open, or overlapping bodies that the mesh
integrals would count twice) of its filled voxelisation (the voxels as point masses
plus each voxel's own ``m h^2 / 6``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mirascene.geometry.types import Sim3
from mirascene.geometry.voxels import voxelize
from mirascene.physics.config import ExportConfig
from mirascene.physics.floor import floor_basis
from mirascene.physics.types import Floor

CONVEX_SHARE = 0.92
"""A solid filling at least this share of its convex hull is taken as convex (one part)."""


@dataclass(frozen=True, eq=False)
class Body:
    """One object as a rigid body of the floor frame."""

    name: str
    position: np.ndarray
    """``(3,)`` centre of mass, floor frame."""
    visual: object
    """``trimesh.Trimesh``: the posed mesh, floor-frame axes, relative to ``position``."""
    parts: tuple
    """Convex ``trimesh.Trimesh`` collision parts, same frame as ``visual``."""
    mass: float
    inertia: np.ndarray
    """``(3, 3)`` inertia tensor about the centre of mass, floor-frame axes."""
    volume: float


@dataclass(frozen=True, eq=False)
class SimScene:
    """A scene ready for a simulator: bodies over a static floor ``z = 0``."""

    bodies: tuple[Body, ...]
    camera_to_floor: Sim3
    """Rigid map from the camera frame to the floor frame."""
    config: ExportConfig


def camera_to_floor(floor: Floor) -> Sim3:
    """``p_f = B^T (p - c)`` as a Sim(3) (module docstring)."""
    b = floor_basis(np.asarray(floor.normal))
    c = np.asarray(floor.centre, dtype=np.float64)
    c = c - floor.signed_distance(c) * np.asarray(floor.normal)  # on the plane
    return Sim3(1.0, b.T, -b.T @ c)


def fallback_floor(meshes: Sequence, poses: Sequence[Sim3]) -> Floor:
    """A floor under the lowest vertex with the camera's up ``+Y`` as normal (for a scene
    without a fitted floor)."""
    low = min(float(p.apply(np.asarray(m.vertices))[:, 1].min()) for m, p in zip(meshes, poses))
    centre = np.mean([p.translation for p in poses], axis=0)
    centre[1] = low
    return Floor((0.0, 1.0, 0.0), -low, "ok", "none", 0, 0, 0.0, 1.0, 0.0, tuple(centre))


def convex_parts(mesh, config: ExportConfig, solid_volume: float) -> list:
    """Convex parts of a (floor-frame) ``trimesh.Trimesh``: its hull when the object fills
    ``CONVEX_SHARE`` of it; else, for a mesh of several bodies (a procedural asset's
    primitives), each body's hull where the body is convex and CoACD's parts of the others;
    else CoACD's decomposition of the mesh (at most ``max_convex_hulls`` parts per call)."""
    hull = mesh.convex_hull
    if hull.volume <= 0 or solid_volume >= CONVEX_SHARE * hull.volume:
        return [hull]
    bodies = mesh.split(only_watertight=False) if mesh.body_count > 1 else [mesh]
    if len(bodies) == 1:
        return _coacd(mesh, config) or [hull]
    out = []
    for body in bodies:
        h = body.convex_hull
        if h.volume <= 0:
            continue
        convex = body.is_watertight and body.volume >= CONVEX_SHARE * h.volume
        out.extend([h] if convex else _coacd(body, config) or [h])
    return out or [hull]


def _coacd(mesh, config: ExportConfig) -> list:
    """CoACD's convex parts of one mesh (its manifold preprocessing only when it is not
    closed); the parts with volume."""
    import trimesh

    try:  # coacd's bundled libraries break a later `import open3d` (std::bad_cast): open3d first
        import open3d  # noqa: F401
    except ImportError:
        pass
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)),
        threshold=config.coacd_threshold,
        max_convex_hull=config.max_convex_hulls,
        preprocess_mode="off" if mesh.is_watertight else "auto",
        resolution=400,
        mcts_nodes=8,
        mcts_iterations=20,
        mcts_max_depth=2,
        seed=config.seed,
    )
    out = [trimesh.Trimesh(v, f, process=True).convex_hull for v, f in parts]
    return [p for p in out if p.volume > 0]


def make_body(
    name: str, mesh, pose: Sim3, to_floor: Sim3, config: ExportConfig, resolution: int = 48
) -> Body:
    """The :class:`Body` of canonical ``mesh`` at camera ``pose`` (module docstring)."""
    world = Sim3(
        pose.scale * to_floor.scale,
        to_floor.rotation @ pose.rotation,
        to_floor.apply(pose.translation),
    )
    visual = mesh.copy()
    visual.apply_transform(world.matrix)
    if visual.body_count == 1 and visual.is_watertight and visual.volume > 0:  # exact integrals
        volume = float(visual.volume)
        mass = config.density * volume
        com = np.asarray(visual.center_mass, dtype=np.float64)
        inertia = np.asarray(visual.moment_inertia, dtype=np.float64) * config.density
    else:
        volume, mass, com, inertia = _voxel_mass(name, mesh, world, config.density, resolution)
    visual.apply_translation(-com)
    parts = convex_parts(visual, config, volume)
    return Body(name, com, visual, tuple(parts), float(mass), inertia, float(volume))


def _voxel_mass(name: str, mesh, world: Sim3, density: float, resolution: int):
    """``(volume, mass, centre of mass, inertia)`` of the filled voxelisation of a mesh that is
    not closed, the voxels as point masses plus each voxel's own ``m h^2 / 6``."""
    grid = voxelize(mesh, resolution, fill=True)
    idx = np.argwhere(grid)
    if len(idx) == 0:
        raise ValueError(f"{name}: the mesh encloses no volume")
    h = world.scale / resolution
    points = world.apply((idx + 0.5) / resolution - 0.5)
    volume = len(idx) * h**3
    mass = density * volume
    com = points.mean(axis=0)
    r = points - com
    m = mass / len(points)
    inertia = m * (np.eye(3) * (r * r).sum() - r.T @ r) + np.eye(3) * mass * h * h / 6
    return float(volume), float(mass), com, inertia


def sim_scene(
    names: Sequence[str],
    meshes: Sequence,
    poses: Sequence[Sim3],
    floor: Floor | None,
    config: ExportConfig | None = None,
) -> SimScene:
    """Bodies of posed canonical ``meshes`` (camera frame) over ``floor`` (a fallback floor
    under the scene when None or not ok)."""
    cfg = config or ExportConfig()
    if floor is None or not floor.ok:
        floor = fallback_floor(meshes, poses)
    centre = np.mean([p.translation for p in poses], axis=0)  # the frame's origin under them
    floor = dataclasses.replace(floor, centre=tuple(float(x) for x in centre))
    to_floor = camera_to_floor(floor)
    bodies = [make_body(n, m, p, to_floor, cfg) for n, m, p in zip(names, meshes, poses)]
    return SimScene(tuple(bodies), to_floor, cfg)


__all__ = [
    "CONVEX_SHARE",
    "Body",
    "SimScene",
    "camera_to_floor",
    "convex_parts",
    "fallback_floor",
    "make_body",
    "sim_scene",
]
