"""Posed objects as solids: occupancy grids of their canonical meshes, overlap tests and
distances along a direction.

An object is the filled surface voxelisation of its canonical mesh (``N^3`` voxels of side
``h = 1 / N`` over ``[-0.5, 0.5]^3``, :func:`mirascene.geometry.voxels.voxelize`), posed by its
Sim(3) ``x = s R c + t``. A camera point ``x`` is inside object ``b`` when its canonical point
``c = R^T (x - t) / s`` falls in an occupied voxel. Two objects are *separated* when no sample
point of either (every surface voxel centre and a subsample of interior ones) lies in the other
grown by one voxel (so contact leaves a gap of at most about one voxel, ``s / N``); their
overlap volume is estimated from the interior samples of each inside the other (ungrown).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from mirascene.geometry.types import Sim3
from mirascene.geometry.voxels import voxelize


@dataclass(frozen=True, eq=False)
class Solid:
    """One object's canonical solid and its sample points."""

    grid: np.ndarray
    """``(N, N, N)`` bool filled occupancy."""
    grown: np.ndarray
    """``(N, N, N)`` bool, ``grid`` dilated by one voxel (26-neighbourhood)."""
    surface: np.ndarray
    """``(S, 3)`` canonical centres of (a subsample of) the surface voxels."""
    interior: np.ndarray
    """``(I, 3)`` canonical centres of a uniform subsample of all occupied voxels."""
    fraction: float
    """Occupied voxels over all ``N^3``: the canonical volume (the cube has volume 1)."""
    vertices: np.ndarray
    """``(V, 3)`` canonical mesh vertices (for exact lowest points)."""
    faces: np.ndarray | None = None
    """``(F, 3)`` the mesh's triangles (for exact gaps along a direction, :func:`ray_gap`)."""

    @property
    def resolution(self) -> int:
        return int(self.grid.shape[0])

    def volume(self, pose: Sim3) -> float:
        """Volume in camera units: ``fraction s^3``."""
        return self.fraction * pose.scale**3

    def contains(self, points: np.ndarray, pose: Sim3, grown: bool = False) -> np.ndarray:
        """``(M,)`` bool: the ``(M, 3)`` camera points inside the posed solid (or its grown
        version)."""
        c = (np.asarray(points, dtype=np.float64) - pose.translation) @ pose.rotation / pose.scale
        n = self.resolution
        idx = np.floor((c + 0.5) * n).astype(np.int64)
        inside = ((idx >= 0) & (idx < n)).all(axis=1)
        out = np.zeros(len(c), dtype=bool)
        i = idx[inside]
        out[inside] = (self.grown if grown else self.grid)[i[:, 0], i[:, 1], i[:, 2]]
        return out

    def samples(self, pose: Sim3) -> np.ndarray:
        """``(S + I, 3)`` camera points of the surface and interior samples."""
        return pose.apply(np.concatenate([self.surface, self.interior]))


def make_solid(mesh, resolution: int, max_points: int = 6000, seed: int = 0) -> Solid:
    """The :class:`Solid` of a canonical ``trimesh.Trimesh`` at ``resolution`` with at most
    ``max_points`` surface and ``max_points // 2`` interior samples (deterministic)."""
    grid = voxelize(mesh, resolution, fill=True)
    if not grid.any():  # a degenerate mesh: its surface voxels at least
        grid = voxelize(mesh, resolution)
    n = resolution
    eroded = ndimage.binary_erosion(grid, np.ones((3, 3, 3), bool), border_value=0)
    grown = ndimage.binary_dilation(grid, np.ones((3, 3, 3), bool))
    rng = np.random.default_rng(seed)
    surface = _centres(np.argwhere(grid & ~eroded), n, max_points, rng)
    interior = _centres(np.argwhere(grid), n, max(max_points // 2, 1), rng)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    return Solid(grid, grown, surface, interior, float(grid.mean()), vertices, faces)


def _centres(idx: np.ndarray, n: int, most: int, rng: np.random.Generator) -> np.ndarray:
    if len(idx) > most:
        idx = idx[np.sort(rng.choice(len(idx), most, replace=False))]
    return (idx + 0.5) / n - 0.5


def moved(pose: Sim3, shift: np.ndarray) -> Sim3:
    """``pose`` translated by ``shift (3,)`` in the camera frame."""
    return Sim3(pose.scale, pose.rotation, pose.translation + np.asarray(shift, float))


def separated(a: Solid, pa: Sim3, b: Solid, pb: Sim3) -> bool:
    """No sample of ``a`` inside ``b`` grown, and none of ``b`` inside ``a`` grown."""
    if not _boxes_meet(a, pa, b, pb):
        return True
    if b.contains(a.samples(pa), pb, grown=True).any():
        return False
    return not a.contains(b.samples(pb), pa, grown=True).any()


def overlap_volume(a: Solid, pa: Sim3, b: Solid, pb: Sim3) -> float:
    """Estimated shared volume (camera units): the mean over both objects of the share of its
    interior samples inside the other, times its volume."""
    if not _boxes_meet(a, pa, b, pb):
        return 0.0
    va = float(b.contains(pa.apply(a.interior), pb).mean()) * a.volume(pa)
    vb = float(a.contains(pb.apply(b.interior), pa).mean()) * b.volume(pb)
    return 0.5 * (va + vb)


def lowest(solid: Solid, pose: Sim3, normal: np.ndarray, offset: float) -> float:
    """The smallest signed height ``n . x + d`` of the posed mesh vertices."""
    return float((pose.apply(solid.vertices) @ np.asarray(normal) + offset).min())


def first_change(
    a: Solid,
    pa: Sim3,
    b: Solid,
    pb: Sim3,
    direction: np.ndarray,
    t_max: float,
    step: float,
    bisections: int = 8,
) -> float | None:
    """The smallest ``t`` in ``(0, t_max]`` at which ``separated(a moved by t d, b)`` differs
    from its value at ``t = 0`` (to ``step / 2^bisections``), or None when it never does.

    From an overlap it is the distance ``a`` must move along ``d`` to come free; from a
    separation, the distance it may move before it touches ``b``."""
    d = np.asarray(direction, dtype=np.float64)
    start = separated(a, pa, b, pb)
    lo, t = 0.0, None
    for k in range(1, int(np.ceil(t_max / step)) + 1):
        tk = min(k * step, t_max)
        if separated(a, moved(pa, tk * d), b, pb) != start:
            t = tk
            break
        lo = tk
    if t is None:
        return None
    hi = t
    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        if separated(a, moved(pa, mid * d), b, pb) != start:
            hi = mid
        else:
            lo = mid
    return hi


def ray_gap(a: Solid, pa: Sim3, b: Solid, pb: Sim3, direction: np.ndarray) -> float | None:
    """How far posed mesh ``a`` moves along ``direction`` before its surface meets ``b``'s, by
    casting rays from ``a``'s vertices and face centres along ``direction`` onto ``b`` and
    from ``b``'s against it onto ``a`` (exact where the first contact is at one of those
    points; None when no ray hits, or without faces)."""
    import trimesh

    if a.faces is None or b.faces is None or len(a.faces) == 0 or len(b.faces) == 0:
        return None
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    best = np.inf
    for src, ps, dst, pd, sign in ((a, pa, b, pb, 1.0), (b, pb, a, pa, -1.0)):
        v = ps.apply(src.vertices)
        origins = np.concatenate([v, v[src.faces].mean(axis=1)])
        target = trimesh.Trimesh(pd.apply(dst.vertices), dst.faces, process=False)
        dirs = np.tile(sign * d, (len(origins), 1))
        hits, rays, _ = target.ray.intersects_location(origins, dirs, multiple_hits=False)
        if len(rays):
            best = min(best, float(((hits - origins[rays]) @ (sign * d)).min()))
    return None if not np.isfinite(best) else max(best, 0.0)


def _boxes_meet(a: Solid, pa: Sim3, b: Solid, pb: Sim3) -> bool:
    """Whether the camera-frame bounding spheres of the two canonical cubes meet."""
    ra, rb = 0.87 * pa.scale, 0.87 * pb.scale  # half-diagonal of the unit cube, sqrt(3) / 2
    return float(np.linalg.norm(pa.translation - pb.translation)) <= ra + rb


__all__ = [
    "Solid",
    "first_change",
    "lowest",
    "make_solid",
    "moved",
    "overlap_volume",
    "ray_gap",
    "separated",
]
