"""Mesh files as assets: OBJ, PLY, STL, GLB / glTF through ``trimesh.load``.

A file is read as one triangle mesh (a multi-node scene is flattened with its node transforms,
``force="mesh"``), then normalised to the canonical frame. The up axis defaults to each format's
convention: glTF is Y-up by specification and OBJ is Y-up by common practice (Blender, Maya and
most DCC exports); STL and PLY are taken as Z-up (CAD, 3D printing, scanners). Pass ``up`` when
a file differs.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from mirascene.assets.normalize import UpAxis, normalize_mesh
from mirascene.assets.types import Asset

FILE_LICENCE = "unknown (user-supplied file)"
SOURCE = "file"

FORMAT_UP: dict[str, UpAxis] = {".obj": "y", ".glb": "y", ".gltf": "y", ".ply": "z", ".stl": "z"}
"""Supported extensions (lower case) and the up axis assumed when none is given."""


def read_mesh(path: str | os.PathLike) -> trimesh.Trimesh:
    """The triangle mesh stored in ``path``, as written (no normalisation).

    Visuals (UV texture with its material, or vertex colours) are kept where trimesh reads them.

    Raises:
        ValueError: naming the file, when it is missing, has an unsupported extension, cannot
            be parsed, or holds no triangles (an empty file, a point cloud) or non-finite
            vertices.
    """
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in FORMAT_UP:
        raise ValueError(
            f"{p}: unsupported mesh format {ext or '(no extension)'!r}; "
            f"supported: {', '.join(sorted(FORMAT_UP))}"
        )
    if not p.is_file():
        raise ValueError(f"{p}: no such file")
    try:
        loaded = trimesh.load(str(p), force="mesh")
    except Exception as err:  # trimesh raises many types on malformed input
        raise ValueError(
            f"{p}: could not read as {ext[1:].upper()} ({type(err).__name__}: {err})"
        ) from err
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError(f"{p}: holds no triangle mesh (got {type(loaded).__name__})")
    if len(loaded.faces) == 0 or len(loaded.vertices) == 0:
        raise ValueError(f"{p}: no triangles read (an empty or corrupt file, or a point cloud)")
    if not np.isfinite(loaded.vertices).all():
        raise ValueError(f"{p}: the mesh has non-finite vertex coordinates")
    return loaded


def load_mesh_file(
    path: str | os.PathLike,
    up: UpAxis | None = None,
    name: str | None = None,
    family: str = "user",
    licence: str = FILE_LICENCE,
    margin: float = 0.02,
) -> Asset:
    """A mesh file as a canonical :class:`~mirascene.assets.types.Asset`.

    Args:
        path: an ``.obj``, ``.ply``, ``.stl``, ``.glb`` or ``.gltf`` file.
        up: the file's up axis; None takes the format's convention (:data:`FORMAT_UP`).
        name: asset name; defaults to ``file/<stem>``.
        family: category for held-out splits.
        licence: licence of the file's content, as known to the caller.
        margin: normalisation margin (see :func:`~mirascene.assets.normalize.normalize_mesh`).

    Raises:
        ValueError: naming the file, for a missing, unsupported, corrupt or empty file.
    """
    p = Path(path)
    mesh = read_mesh(p)
    axis = FORMAT_UP[p.suffix.lower()] if up is None else up
    try:
        canonical = normalize_mesh(mesh, margin=margin, up=axis)
    except ValueError as err:
        raise ValueError(f"{p}: {err}") from err
    return Asset(
        name=name if name is not None else f"file/{p.stem}",
        family=family,
        source=SOURCE,
        licence=licence,
        mesh=canonical,
    )


__all__ = ["FILE_LICENCE", "FORMAT_UP", "load_mesh_file", "read_mesh"]
