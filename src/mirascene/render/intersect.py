"""Pixel-centre rays and exact first hits of posed meshes (Embree through trimesh).

One ray per pixel centre, in the OpenGL camera frame of docs/conventions.md: pixel ``(i, j)`` has
its
centre at ``(u, v) = (j + 0.5, i + 0.5)`` and its ray leaves the origin along
``q = ((u - cx) / fx, -(v - cy) / fy, -1)``. Embree (``trimesh.ray.ray_pyembree``) works in
float32 and only *picks* the first triangle; the hit itself is recomputed in float64 on that
triangle in the camera frame (the Moller-Trumbore test, rearranged in :func:`_planes`) along the
*unnormalised* ``q``, so the ray parameter is the depth: the hit point is exactly ``P = d q``,
i.e. ``unproject_depth(d)`` at that pixel, and the CCM ``C(u) = S^-1(P)`` (``S(p) = s R p + t``)
satisfies ``S(C(u)) = P`` to rounding. Barycentric interpolation of the canonical vertices
gives the same ``C(u)`` to float64 rounding, since ``P`` lies in the triangle's plane.

Two strategies give the same hits (tested), at different costs:

- ``combined``: all items in the camera frame, concatenated into one mesh with a per-face item
  id, one Embree scene built per view, one cast of every pixel;
- ``instanced``: each item cast alone against its *canonical* mesh, rays mapped into its frame
  (``o = S^-1(0)``, ``d' = R^T d``), only the pixels of its projected bounding box; the nearest
  float64 depth wins per pixel. The Embree scene of a mesh is built once and kept on the mesh
  (``mesh.ray``; every scene on one Embree device, :func:`_shared_device_intersector`), so
  views of the same assets skip the build (about 1 us per face in embreex), and the per-item
  casts are the amodal masks as well.

References: Moller & Trumbore, "Fast, minimum storage ray-triangle intersection", JGT 1997;
Wald et al., "Embree: a kernel framework for efficient CPU ray tracing", SIGGRAPH 2014.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import Literal

import numpy as np

from mirascene.assets.types import PosedObject
from mirascene.geometry.points import column_extent
from mirascene.geometry.types import PinholeCamera

__all__ = ["Hits", "Strategy", "camera_rays", "cast"]

Strategy = Literal["combined", "instanced"]


def _view_directions(camera: PinholeCamera) -> np.ndarray:
    """``(H*W, 3)`` float64 unnormalised ray directions ``q`` with ``q_z = -1``, row-major."""
    k = camera.intrinsics
    u = np.arange(camera.width, dtype=np.float64) + 0.5
    v = np.arange(camera.height, dtype=np.float64) + 0.5
    q = np.empty((camera.height, camera.width, 3))
    q[..., 0] = ((u - k[0, 2]) / k[0, 0])[None, :]
    q[..., 1] = (-(v - k[1, 2]) / k[1, 1])[:, None]
    q[..., 2] = -1.0
    return q.reshape(-1, 3)


def camera_rays(camera: PinholeCamera) -> tuple[np.ndarray, np.ndarray]:
    """Rays through the pixel centres, OpenGL camera frame, row-major (pixel ``i * W + j``).

    Direction of pixel ``(i, j)``: ``normalise((u - cx) / fx, -(v - cy) / fy, -1)`` with
    ``u = j + 0.5``, ``v = i + 0.5``.

    Returns:
        ``origins (H*W, 3)`` (all zero) and ``directions (H*W, 3)`` unit vectors, float64.
    """
    q = _view_directions(camera)
    return np.zeros_like(q), q / np.linalg.norm(q, axis=1, keepdims=True)


@dataclass(frozen=True)
class Hits:
    """First hits of one ray cast (:func:`cast`), one row per pixel that hit something."""

    pixel: np.ndarray
    """``(n,)`` int64 flat pixel index ``i * W + j``, increasing."""
    item: np.ndarray
    """``(n,)`` int64 input mesh hit: ``0..K-1`` objects, ``K..K+E-1`` environment."""
    face: np.ndarray
    """``(n,)`` int64 face of that item's own mesh."""
    depth: np.ndarray
    """``(n,)`` float64 ``d = -Z``; the hit point is ``d q`` (see the module docstring)."""
    points: np.ndarray
    """``(n, 3)`` float64 camera-frame hit points ``d q``."""
    barycentric: np.ndarray
    """``(n, 3)`` float64 weights of the face's vertices (sum 1; a hair outside ``[0, 1]`` on
    silhouettes, where float32 Embree and the float64 test disagree by an ulp)."""
    normals: np.ndarray
    """``(n, 3)`` float64 unit geometric face normals in the camera frame, turned to the camera
    (``n . q < 0``)."""


@dataclass(frozen=True, eq=False)
class _SceneMesh:
    """All items in the camera frame, concatenated (objects first, then environment)."""

    vertices: np.ndarray  # (V, 3) float64, camera frame
    faces: np.ndarray  # (F, 3) int64 into vertices
    face_item: np.ndarray  # (F,) int64 item of each face
    face_start: np.ndarray  # (M + 1,) first face of each item
    vertex_start: np.ndarray  # (M + 1,) first vertex of each item


def _assemble(items: Sequence[PosedObject]) -> _SceneMesh:
    verts = [it.pose.apply(np.asarray(it.mesh.vertices, dtype=np.float64)) for it in items]
    faces = [np.asarray(it.mesh.faces, dtype=np.int64).reshape(-1, 3) for it in items]
    vstart = np.cumsum([0] + [len(v) for v in verts])
    fstart = np.cumsum([0] + [len(f) for f in faces])
    shifted = [f + s for f, s in zip(faces, vstart)]
    return _SceneMesh(
        vertices=np.concatenate([np.zeros((0, 3)), *verts]),
        faces=np.concatenate([np.zeros((0, 3), dtype=np.int64), *shifted]),
        face_item=np.repeat(np.arange(len(items)), np.diff(fstart)),
        face_start=fstart,
        vertex_start=vstart,
    )


@cache
def _shared_device_intersector():
    """A trimesh ``RayMeshIntersector`` whose Embree scenes share one device for the whole
    process. trimesh builds each mesh's scene on a device of its own, and embreex crashed (a
    segmentation fault in scene construction) once a few hundred such scenes were alive at
    once, e.g. the data engine's cache of pybullet meshes; one device holds thousands."""
    from embreex import rtcore, rtcore_scene
    from embreex.mesh_construction import TriangleMesh
    from trimesh import caching
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    device = rtcore.EmbreeDevice()

    class Scene:
        """An Embree scene of a mesh on the shared device, in trimesh's precision frame
        (vertices shifted to their minimum and scaled by ``scale``; rays likewise)."""

        def __init__(self, vertices, faces, scale):
            v = np.array(vertices, dtype=np.float64)
            self.origin, self.scale = column_extent(v)[0], float(scale)
            self.scene = rtcore_scene.EmbreeScene(device)
            v = ((v - self.origin) * self.scale).astype(np.float32)
            TriangleMesh(scene=self.scene, vertices=v, indices=np.asarray(faces, dtype=np.int32))

        def run(self, origins, directions, **kwargs):
            o = (np.array(origins, dtype=np.float64) - self.origin) * self.scale
            return self.scene.run(o.astype(np.float32), directions.astype(np.float32), **kwargs)

    class SharedDeviceIntersector(RayMeshIntersector):
        """trimesh's Embree intersector, its scene on the shared device."""

        @caching.cache_decorator
        def _scene(self):
            return Scene(self.mesh.vertices, self.mesh.faces, self._scale)

    return SharedDeviceIntersector


def _intersector(mesh):
    """The Embree intersector of ``mesh`` in its own frame, on the shared device
    (:func:`_shared_device_intersector`). It replaces trimesh's ``mesh.ray`` and caches its
    scene on the mesh's content hash, so it is reused across views."""
    kind = _shared_device_intersector()
    if not isinstance(getattr(mesh, "ray", None), kind):
        mesh.ray = kind(mesh)
    return mesh.ray


def _cast_alone(item: PosedObject, dirs: np.ndarray) -> np.ndarray:
    """``(n,)`` int64 first face of ``item.mesh`` hit by unit camera rays from the origin, -1
    if none: the rays are mapped into the canonical frame (``S^-1(0)``, ``R^T d``)."""
    if len(dirs) == 0 or len(item.mesh.faces) == 0:
        return np.full(len(dirs), -1, dtype=np.int64)
    origin = item.pose.inverse().translation
    local = dirs @ item.pose.rotation  # rows (R^T d)^T
    hit = _intersector(item.mesh).intersects_first(np.broadcast_to(origin, local.shape), local)
    return np.asarray(hit, dtype=np.int64)


def _cast_combined(scene: _SceneMesh, dirs: np.ndarray) -> np.ndarray:
    """``(N,)`` int64 first face of the camera-frame scene mesh hit by each ray, -1 if none."""
    if len(scene.faces) == 0:
        return np.full(len(dirs), -1, dtype=np.int64)
    import trimesh

    mesh = trimesh.Trimesh(scene.vertices, scene.faces, process=False, validate=False)
    hit = _shared_device_intersector()(mesh).intersects_first(np.zeros_like(dirs), dirs)
    return np.asarray(hit, dtype=np.int64)


def _window_pixels(vertices: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    """Flat indices of the pixels whose centres may see the convex hull of camera-frame
    ``vertices``: their projected bounding box plus one pixel, or every pixel when a vertex is
    not in front of the camera."""
    h, w = camera.height, camera.width
    d = -vertices[:, 2]
    if len(vertices) == 0 or not (d > 1e-12).all():
        r0, r1, c0, c1 = 0, h, 0, w
    else:
        k = camera.intrinsics
        u = k[0, 2] + k[0, 0] * vertices[:, 0] / d
        v = k[1, 2] - k[1, 1] * vertices[:, 1] / d
        clip = lambda x, n: int(np.clip(x, 0, n))
        # centre j + 0.5 in [u.min, u.max], one pixel of slack for the float32 cast
        c0, c1 = clip(np.floor(u.min() - 0.5) - 1, w), clip(np.ceil(u.max() - 0.5) + 2, w)
        r0, r1 = clip(np.floor(v.min() - 0.5) - 1, h), clip(np.ceil(v.max() - 0.5) + 2, h)
    return (np.arange(r0, r1)[:, None] * w + np.arange(c0, c1)[None, :]).reshape(-1)


def _planes(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Moller-Trumbore terms of triangles ``(n, 3, 3)`` for rays ``t q`` from the origin.

    With ``e1 = v1 - v0``, ``e2 = v2 - v0``, ``n = e1 x e2``, the ray meets the plane at
    ``t = (n . v0) / (n . q)`` with barycentrics ``b1 = ((e2 x v0) . q) / (n . q)`` and
    ``b2 = ((v0 x e1) . q) / (n . q)`` (Cramer's rule on ``v0 + b1 e1 + b2 e2 = t q``).

    Returns:
        ``m (n, 3, 3)`` float64 with rows ``n, e2 x v0, v0 x e1``, and ``n . v0 (n,)``.
    """
    v0 = tri[:, 0]
    e1, e2 = tri[:, 1] - v0, tri[:, 2] - v0
    n = np.cross(e1, e2)
    return np.stack([n, np.cross(e2, v0), np.cross(v0, e1)], axis=1), np.einsum("ij,ij->i", n, v0)


def _refine(scene: _SceneMesh, q: np.ndarray, pixel: np.ndarray, face: np.ndarray) -> Hits:
    """Exact float64 hits of rays ``q[pixel]`` on the scene faces Embree picked."""
    if len(face) > len(scene.faces):  # cheaper per face than per hit
        m, offset = _planes(scene.vertices[scene.faces])
        m, offset = m[face], offset[face]
    else:
        m, offset = _planes(scene.vertices[scene.faces[face]])
    qp = q[pixel]
    r = np.einsum("nij,nj->ni", m, qp)  # (n . q, b1 (n . q), b2 (n . q))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = offset / r[:, 0]
        b12 = r[:, 1:] / r[:, :1]
    ok = np.isfinite(t) & (t > 0)  # a ray in the triangle's plane counts as a miss
    if not ok.all():
        pixel, face, t, b12, r, qp, m = (a[ok] for a in (pixel, face, t, b12, r, qp, m))
    n = m[:, 0] * (-np.sign(r[:, 0]) / np.linalg.norm(m[:, 0], axis=1))[:, None]
    item = scene.face_item[face]
    return Hits(
        pixel=pixel,
        item=item,
        face=face - scene.face_start[item],
        depth=t,
        points=t[:, None] * qp,
        barycentric=np.concatenate([1.0 - b12.sum(axis=1, keepdims=True), b12], axis=1),
        normals=n,
    )


def _coverage_combined(
    items: Sequence[PosedObject], scene: _SceneMesh, camera, dirs, hits: Hits, alone: int
) -> list[np.ndarray]:
    """Each of the first ``alone`` items cast alone, only on the rays that can add to what the
    combined cast showed of it: inside its projected bounding box, hitting something in the full
    scene (a ray that misses everything misses the item too) and not already showing it."""
    hit_any = np.zeros(len(dirs), dtype=bool)
    hit_any[hits.pixel] = True
    coverage = []
    for idx in range(alone):
        v_cam = scene.vertices[scene.vertex_start[idx] : scene.vertex_start[idx + 1]]
        shown = hits.pixel[hits.item == idx]
        rays = _window_pixels(v_cam, camera)
        todo = hit_any[rays]
        todo[np.isin(rays, shown, assume_unique=True)] = False
        rays = rays[todo]
        extra = rays[_cast_alone(items[idx], dirs[rays]) >= 0]
        coverage.append(np.union1d(shown, extra))
    return coverage


def cast_with_coverage(
    items: Sequence[PosedObject], camera: PinholeCamera, strategy: Strategy, alone: int = 0
) -> tuple[Hits, list[np.ndarray]]:
    """:func:`cast`, and the sorted flat pixels each of the first ``alone`` items covers when
    cast alone (its amodal mask; it always contains the pixels where it is visible)."""
    if strategy not in ("combined", "instanced"):
        raise ValueError(f"strategy must be 'combined' or 'instanced', got {strategy!r}")
    scene = _assemble(items)
    q = _view_directions(camera)
    dirs = q / np.linalg.norm(q, axis=1, keepdims=True)
    if strategy == "combined":
        face = _cast_combined(scene, dirs)
        pixel = np.flatnonzero(face >= 0)
        hits = _refine(scene, q, pixel, face[pixel])
        return hits, _coverage_combined(items, scene, camera, dirs, hits, alone)
    best_t = np.full(len(q), np.inf)
    best_face = np.full(len(q), -1, dtype=np.int64)
    coverage = []
    for idx, item in enumerate(items):
        v_cam = scene.vertices[scene.vertex_start[idx] : scene.vertex_start[idx + 1]]
        rays = _window_pixels(v_cam, camera)
        face = _cast_alone(item, dirs[rays])
        rays, face = rays[face >= 0], face[face >= 0] + scene.face_start[idx]
        tri = scene.vertices[scene.faces[face]]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        with np.errstate(divide="ignore", invalid="ignore"):  # t = (n . v0) / (n . q)
            t = np.einsum("ij,ij->i", n, tri[:, 0]) / np.einsum("ij,ij->i", n, q[rays])
        t = np.where(np.isfinite(t) & (t > 0), t, np.inf)
        if idx < alone:
            coverage.append(rays)  # sorted: windows are row-major
        closer = t < best_t[rays]
        best_t[rays[closer]] = t[closer]
        best_face[rays[closer]] = face[closer]
    pixel = np.flatnonzero(best_face >= 0)
    return _refine(scene, q, pixel, best_face[pixel]), coverage


def cast(
    items: Sequence[PosedObject], camera: PinholeCamera, *, strategy: Strategy = "instanced"
) -> Hits:
    """One first-hit ray cast of every item through every pixel centre (module docstring)."""
    return cast_with_coverage(items, camera, strategy)[0]
