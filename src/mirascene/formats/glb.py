"""GLB writers and readers for scenes and stand-alone canonical objects (stage ``export``).

Two glTF binary layouts, both from docs/conventions.md, "Conventions":

- **Scene GLB** (``scene.glb``, ``gt/scene_camera.glb``): the glTF world frame *is* the OpenGL
  camera frame (+X right, +Y up, -Z forward; already Y-up, so no conversion). Node
  ``object_NNN`` holds the canonical mesh (Z-up, inside ``[-0.5, 0.5]^3``) as its geometry and
  the canonical-to-camera similarity ``[[s R, t], [0, 1]]`` as its node matrix, so that a viewer
  shows the posed scene and a reader gets mesh and pose back separately.
- **Object GLB** (``objects/NNN.glb``): one canonical mesh, rotated to glTF's Y-up by
  :data:`Y_UP_FROM_Z_UP`, ``(x, y, z) -> (x, z, -y)``: the rotation by -90 deg about +X
  (right-handed), which takes canonical up ``+Z`` to glTF up ``+Y`` and canonical ``+Y`` to
  ``-Z``. This is the axis change of Blender's glTF exporter, and its inverse (+90 deg about X)
  is what the official release applies to its ``NNN.glb`` meshes on loading. (docs/conventions.md's
  "+90
  deg rotation about X from canonical Z-up" names that inverse; taken as an active rotation of
  the points, +90 deg about X would send +Z to -Y, i.e. upside down.)

Reading goes through trimesh with ``process=False``: trimesh's default processing merges
coincident vertices on load, which renumbers vertices and loses per-vertex colours and UV seams.
"""

from __future__ import annotations

import io
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from mirascene.formats.atomic import write_bytes_atomic
from mirascene.geometry.transforms import Y_UP_FROM_Z_UP, Z_UP_FROM_Y_UP
from mirascene.geometry.types import Sim3

__all__ = [
    "FLOOR_NODE",
    "Y_UP_FROM_Z_UP",
    "Z_UP_FROM_Y_UP",
    "SceneObject",
    "object_node_name",
    "read_object_glb",
    "read_scene_glb",
    "write_object_glb",
    "write_scene_glb",
    "y_up_to_z_up",
    "z_up_to_y_up",
]


FLOOR_NODE = "floor"
"""Name of the floor node of a reconstruction's ``scene.glb`` (stage ``physics``): a square in
the floor plane, camera-frame vertices, identity matrix. Readers of objects skip it (it is not
``object_NNN``); :func:`read_scene_glb` with ``names=[FLOOR_NODE]`` reads it."""
_SIMILARITY_ATOL = 1e-5
"""Orthonormality tolerance for node matrices (files may store float32 matrices)."""
_AUTO_PATTERNS = (re.compile(r"^object_(\d+)$"), re.compile(r"^geometry_(\d+)$"))
"""Object node names tried in turn: ours and the official release's prediction files."""


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object of a scene GLB: its canonical mesh and where it sits in the camera frame."""

    name: str
    """Node name, e.g. ``object_000``."""
    mesh: trimesh.Trimesh
    """The canonical mesh (the node's geometry, untransformed), with its colours / texture."""
    pose: Sim3
    """Canonical-to-camera transform (the node's world matrix)."""

    def posed_mesh(self) -> trimesh.Trimesh:
        """A copy of the mesh with the pose applied (camera-frame vertices)."""
        out = self.mesh.copy()
        out.apply_transform(self.pose.matrix)
        return out


def object_node_name(index: int) -> str:
    """``object_000``, ``object_001``, ... (at least three digits)."""
    return f"object_{index:03d}"


def z_up_to_y_up(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A copy of a canonical Z-up mesh in glTF's Y-up frame, by :data:`Y_UP_FROM_Z_UP`.

    The matrix only permutes coordinates and flips a sign, so :func:`y_up_to_z_up` inverts
    it exactly (bit for bit).
    """
    out = mesh.copy()
    out.apply_transform(Y_UP_FROM_Z_UP)
    return out


def y_up_to_z_up(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A copy of a glTF Y-up mesh in the canonical Z-up frame, by :data:`Z_UP_FROM_Y_UP`."""
    out = mesh.copy()
    out.apply_transform(Z_UP_FROM_Y_UP)
    return out


def write_scene_glb(
    path: str | os.PathLike,
    meshes: Sequence[trimesh.Trimesh],
    poses: Sequence[Sim3],
    names: Sequence[str] | None = None,
) -> None:
    """Write a scene GLB: one node per object, camera frame = glTF world frame. Atomic.

    Args:
        path: output file, usually ``scene.glb`` or ``gt/scene_camera.glb``.
        meshes: ``K >= 1`` canonical meshes (vertex colours and textures are kept).
        poses: ``K`` canonical-to-camera transforms, written as the node matrices.
        names: ``K`` unique node names; default ``object_000``, ``object_001``, ...

    Raises:
        ValueError: on an empty scene, mismatched lengths or bad names.
    """
    if len(meshes) == 0:
        raise ValueError(f"{path}: a scene GLB needs at least one object")
    if len(poses) != len(meshes):
        raise ValueError(f"{path}: {len(meshes)} meshes but {len(poses)} poses")
    names = [object_node_name(i) for i in range(len(meshes))] if names is None else list(names)
    if len(names) != len(meshes):
        raise ValueError(f"{path}: {len(meshes)} meshes but {len(names)} names")
    if len(set(names)) != len(names) or any(not n or n == "world" for n in names):
        raise ValueError(f"{path}: node names must be unique, non-empty and not 'world'")
    scene = trimesh.Scene()
    for name, mesh, pose in zip(names, meshes, poses):
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ValueError(f"{path}: object {name!r} is not a non-empty triangle mesh")
        scene.add_geometry(_clean_copy(mesh), node_name=name, geom_name=name, transform=pose.matrix)
    write_bytes_atomic(path, scene.export(file_type="glb"))


def read_scene_glb(
    path: str | os.PathLike, names: Sequence[str] | None = None, strict: bool = True
) -> list[SceneObject]:
    """Read a scene GLB back into canonical meshes and poses.

    Object nodes are the ``names`` given or, by default, the top-most nodes called
    ``object_<digits>`` (or, if there are none, ``geometry_<digits>`` as in the official
    release's predictions), ordered by their number. A node's pose is its world matrix
    (``scene.graph.get(name)``, parents included); its mesh is its own geometry together with
    that of its descendants (trimesh splits a multi-primitive glTF mesh into child nodes with
    generated names), expressed in the node's frame.

    Args:
        path: the ``.glb`` file.
        names: node names to read, in this order; default as above.
        strict: when True a node matrix that is not a similarity ``s R`` (``det > 0``) is an
            error; when False it is baked into the vertices and the pose is the identity.

    Returns:
        ``K`` :class:`SceneObject`, ordered as above.

    Raises:
        ValueError: naming ``path``, for a missing or unreadable file, no object nodes, a
            missing name, a node without a triangle mesh, or (``strict``) a non-similarity.
    """
    scene = _load_glb(path)
    graph = scene.graph
    if names is None:
        names = _auto_object_nodes(graph)
        if not names:
            raise ValueError(
                f"{path}: no object_NNN (or geometry_N) nodes; nodes are "
                f"{sorted(n for n in graph.nodes if n != graph.base_frame)}"
            )
    objects = []
    for name in names:
        if name not in graph.nodes:
            raise ValueError(f"{path}: no node named {name!r}")
        world = np.asarray(graph.get(name)[0], dtype=np.float64)
        mesh = _node_mesh(path, scene, name, np.linalg.inv(world))
        try:
            pose = Sim3.from_matrix(world, atol=_SIMILARITY_ATOL)
        except ValueError as err:
            if strict:
                raise ValueError(f"{path}: node {name!r}: {err}") from err
            mesh.apply_transform(world)
            pose = Sim3.identity()
        objects.append(SceneObject(name=name, mesh=mesh, pose=pose))
    return objects


def write_object_glb(path: str | os.PathLike, mesh: trimesh.Trimesh) -> None:
    """Write one canonical (Z-up) mesh as a Y-up glTF binary (:func:`z_up_to_y_up`). Atomic."""
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path}: expected a non-empty triangle mesh")
    scene = trimesh.Scene()
    scene.add_geometry(z_up_to_y_up(_clean_copy(mesh)), node_name="object", geom_name="object")
    write_bytes_atomic(path, scene.export(file_type="glb"))


def read_object_glb(path: str | os.PathLike) -> trimesh.Trimesh:
    """Read a Y-up object GLB back into the canonical Z-up frame (:func:`y_up_to_z_up`).

    Every triangle mesh in the file is taken with its node's world matrix and concatenated.

    Raises:
        ValueError: naming ``path``, for a missing or unreadable file or one without meshes.
    """
    scene = _load_glb(path)
    mesh = _node_mesh(path, scene, scene.graph.base_frame, np.eye(4))
    return y_up_to_z_up(mesh)


def _clean_copy(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A copy ready for glTF export.

    Metadata is dropped (trimesh writes it into the glTF ``extras``, and ``name`` / ``node``
    entries pile up over read-write cycles). glTF has no face colours and trimesh would blend
    them into shared vertex colours, so a face-coloured mesh is unmerged (three vertices per
    face, vertex ``3 f + j`` is corner ``j`` of face ``f``) and written with per-corner colours.
    """
    out = mesh.copy()
    out.metadata = {}
    if out.visual.kind == "face":
        colours = np.repeat(np.asarray(out.visual.face_colors), 3, axis=0)
        out = trimesh.Trimesh(
            out.vertices[out.faces.reshape(-1)],
            np.arange(3 * len(out.faces)).reshape(-1, 3),
            vertex_colors=colours,
            process=False,
        )
    return out


def _load_glb(path: str | os.PathLike) -> trimesh.Scene:
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such file")
    data = path.read_bytes()
    try:
        scene = trimesh.load(io.BytesIO(data), file_type="glb", force="scene", process=False)
    except Exception as err:  # trimesh raises many types on corrupt input
        raise ValueError(
            f"{path}: not a readable glTF binary ({type(err).__name__}: {err})"
        ) from err
    if not isinstance(scene, trimesh.Scene):
        raise ValueError(f"{path}: not a glTF scene")
    return scene


def _auto_object_nodes(graph) -> list[str]:
    parents = graph.transforms.parents
    for pattern in _AUTO_PATTERNS:
        matches = {n for n in graph.nodes if pattern.match(str(n))}

        def has_matching_ancestor(node, matches=matches) -> bool:
            while node in parents:
                node = parents[node]
                if node in matches:
                    return True
            return False

        top = [n for n in matches if not has_matching_ancestor(n)]
        if top:
            return sorted(top, key=lambda n, p=pattern: (int(p.match(n).group(1)), n))
    return []


def _node_mesh(
    path: str | os.PathLike, scene: trimesh.Scene, node: str, to_local: np.ndarray
) -> trimesh.Trimesh:
    """The triangle meshes of ``node`` and its descendants, mapped by ``to_local @ world``."""
    children = scene.graph.transforms.children
    stack, parts = [node], []
    while stack:
        current = stack.pop()
        stack.extend(reversed(children.get(current, [])))
        world, geom_name = scene.graph.get(current)
        if geom_name is None:
            continue
        geom = scene.geometry.get(geom_name)
        if not isinstance(geom, trimesh.Trimesh):
            raise ValueError(
                f"{path}: node {current!r} holds a {type(geom).__name__}, not a triangle mesh"
            )
        part = geom.copy()
        rel = to_local @ np.asarray(world, dtype=np.float64)
        if not np.allclose(rel, np.eye(4), rtol=0.0, atol=1e-12):
            part.apply_transform(rel)
        parts.append(part)
    if not parts:
        raise ValueError(f"{path}: node {node!r} has no mesh")
    return parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)
