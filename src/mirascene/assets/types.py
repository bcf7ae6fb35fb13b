"""Scene content: an asset (a normalised canonical mesh) and an asset placed in the camera frame."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # trimesh is imported lazily by the stages that need meshes
    import trimesh

from mirascene.geometry.types import Sim3


@dataclass(frozen=True, eq=False)
class Asset:
    """One object asset, normalised to the canonical frame (Z-up, bounding box centred, longest
    side spanning ``1 - 2 margin`` inside ``[-0.5, 0.5]^3``)."""

    name: str
    """Unique and stable, e.g. ``procedural/table/000042``, ``pybullet/duck``, ``file/chair``."""
    family: str
    """Category used for held-out splits, e.g. ``table``, ``duck``, ``random_urdf``."""
    source: str
    """``procedural``, ``pybullet`` or ``file``."""
    licence: str
    """Licence of the geometry (and texture) as distributed."""
    mesh: trimesh.Trimesh
    """The canonical mesh; may carry vertex colours or a texture (``mesh.visual``)."""


@dataclass(frozen=True, eq=False)
class PosedObject:
    """A canonical mesh placed in the camera frame, as the renderer takes it."""

    mesh: trimesh.Trimesh
    pose: Sim3
    """Canonical-to-camera transform."""
    color: np.ndarray | None = None
    """``(3,)`` albedo in [0, 1]; None keeps the mesh's own colours or texture (grey if none)."""
