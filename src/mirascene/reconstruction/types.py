"""The reconstruction's per-object results: the model's prediction and the posed object."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mirascene.geometry.types import Sim3, SimilarityFit

if TYPE_CHECKING:  # trimesh is imported lazily by the stages that need meshes
    import trimesh


@dataclass(frozen=True, eq=False)
class ObjectPrediction:
    """What the predict stage returns for one object crop."""

    occupancy: np.ndarray
    """``(N, N, N)`` bool canonical occupancy."""
    ccm: np.ndarray
    """``(R, R, 3)`` float32 crop-space CCM."""
    ccm_valid: np.ndarray
    """``(R, R)`` bool."""
    mesh: trimesh.Trimesh | None = None
    """A canonical mesh, when the predictor has one (oracle mode); else the mesh stage runs
    marching cubes on ``occupancy``."""
    pose: Sim3 | None = None
    """The pose decoded from the layout stream (the Raw-pose and Coord-Cube baselines,
    :mod:`mirascene.reconstruction.baselines`): the align stage takes it as the fit instead of
    fitting CCM pairs. None for the CCM method, whose pose comes from the alignment."""


@dataclass(frozen=True, eq=False)
class ReconstructedObject:
    """One object of a reconstructed scene (stage ``assemble``)."""

    index: int
    """Mask index ``k`` (node ``object_{k:03d}``)."""
    status: str
    """``ok``, or the fit status / failure (``empty mask``, ``insufficient``, ...)."""
    message: str
    mesh: trimesh.Trimesh | None
    """Canonical mesh (None when the object failed before meshing)."""
    fit: SimilarityFit | None
    correspondences: int
