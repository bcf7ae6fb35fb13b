"""Canonical normalisation of object meshes (docs/conventions.md: canonical space is Z-up, ``[-0.5,
0.5]^3``).

An asset enters the canonical frame in three steps, applied as one similarity:

1. up axis: a Y-up input (the glTF and common OBJ convention) is rotated by +90 deg about X,
   ``(x, y, z) -> (x, -z, y)``, so that ``+Y -> +Z`` and ``+Z -> -Y`` (right-handed, ``det = +1``);
   a Z-up input is left as it is;
2. centring: the axis-aligned bounding box is centred at the origin;
3. uniform scale: the longest bounding-box side becomes ``1 - 2 margin``, so the mesh lies in
   ``[-0.5 + margin, 0.5 - margin]`` along its longest axis and strictly inside elsewhere.

Vertex positions change; faces, UVs, vertex colours and materials travel unchanged.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import trimesh

from mirascene.geometry.transforms import Z_UP_FROM_Y_UP

UpAxis = Literal["y", "z"]
"""Up axis of a source mesh: ``"y"`` (glTF, most OBJ exports) or ``"z"`` (CAD, robotics)."""

Y_UP_TO_Z_UP = Z_UP_FROM_Y_UP
"""``(4, 4)`` rotation by +90 deg about X: maps a Y-up frame to the canonical Z-up frame."""


def up_rotation(up: UpAxis) -> np.ndarray:
    """``(4, 4)`` rotation taking a mesh with the given up axis to Z-up.

    Raises:
        ValueError: for an up axis other than ``"y"`` or ``"z"``.
    """
    if up == "z":
        return np.eye(4)
    if up == "y":
        return Y_UP_TO_Z_UP.copy()
    raise ValueError(f"up axis must be 'y' or 'z', got {up!r}")


def normalization_transform(
    vertices: np.ndarray, margin: float = 0.02, up: UpAxis = "z"
) -> np.ndarray:
    """``(4, 4)`` similarity ``S T R`` that :func:`normalize_mesh` applies to ``vertices (V, 3)``.

    ``R`` is :func:`up_rotation`, ``T`` centres the rotated bounding box, ``S`` scales its
    longest side to ``1 - 2 margin``.

    Raises:
        ValueError: when ``margin`` is outside ``[0, 0.5)``, the vertices are empty or not
            finite, or every vertex coincides (zero extent).
    """
    if not 0.0 <= margin < 0.5:
        raise ValueError(f"margin must lie in [0, 0.5), got {margin}")
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"expected (V, 3) vertices with V > 0, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError("mesh has non-finite vertex coordinates")
    rot = up_rotation(up)
    rotated = v @ rot[:3, :3].T
    lo, hi = rotated.min(0), rotated.max(0)
    longest = float((hi - lo).max())
    if not longest > 0:
        raise ValueError("mesh has zero extent (all vertices coincide)")
    s = (1.0 - 2.0 * margin) / longest
    m = np.eye(4)
    m[:3, :3] = s * rot[:3, :3]
    m[:3, 3] = -s * (lo + hi) / 2.0
    return m


def normalize_mesh(
    mesh: trimesh.Trimesh, margin: float = 0.02, up: UpAxis = "z"
) -> trimesh.Trimesh:
    """A normalised copy of ``mesh`` in the canonical frame (see the module docstring).

    Args:
        mesh: any triangle mesh; it is not modified.
        margin: free border on each side of the longest axis, in canonical units.
        up: the input's up axis, ``"y"`` or ``"z"``.

    Returns:
        A new mesh, bounding box centred at the origin, longest side ``1 - 2 margin``, Z-up, with
        the input's visuals (texture and UVs, or vertex / face colours).

    Raises:
        ValueError: for an empty or degenerate mesh, a bad ``margin`` or ``up``.
    """
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise ValueError("cannot normalise an empty mesh (no vertices or no faces)")
    matrix = normalization_transform(mesh.vertices, margin=margin, up=up)
    out = mesh.copy()
    out.apply_transform(matrix)
    return out


def canonical_extent_ok(mesh: trimesh.Trimesh, margin: float = 0.02, atol: float = 1e-9) -> bool:
    """Whether ``mesh`` is in normalised canonical form for ``margin``.

    True when its bounding box is centred at the origin, its longest side is ``1 - 2 margin``
    and it lies inside ``[-0.5, 0.5]^3``, all to ``atol``.
    """
    if len(mesh.vertices) == 0:
        return False
    lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
    return bool(
        np.abs(lo + hi).max() <= 2 * atol
        and abs(float((hi - lo).max()) - (1.0 - 2.0 * margin)) <= atol
        and lo.min() >= -0.5 - atol
        and hi.max() <= 0.5 + atol
    )


__all__ = [
    "Y_UP_TO_Z_UP",
    "UpAxis",
    "canonical_extent_ok",
    "normalization_transform",
    "normalize_mesh",
    "up_rotation",
]
