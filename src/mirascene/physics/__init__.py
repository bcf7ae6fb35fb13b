"""Physically plausible scenes: the floor, support and gravity, no interpenetration, and the
simulator files (MJCF for MuJoCo, URDF for pybullet).

``run_physics`` is the stage that the reconstruction runs after ``align``
(:mod:`mirascene.physics.stage`); ``estimate_floor``, ``settle`` and ``resolve_overlaps`` are its
steps, one module each, with their configs in :mod:`mirascene.physics.config`.
"""

from mirascene.physics.config import (
    ExportConfig,
    FloorConfig,
    PenetrationConfig,
    PhysicsConfig,
    SupportConfig,
    export_preset,
    physics_preset,
)
from mirascene.physics.floor import estimate_floor, floor_mesh
from mirascene.physics.stage import reprojection_change, run_physics
from mirascene.physics.types import FLOOR, Adjustment, Floor, PhysicsObject, PhysicsResult

__all__ = [
    "FLOOR",
    "Adjustment",
    "ExportConfig",
    "Floor",
    "FloorConfig",
    "PenetrationConfig",
    "PhysicsConfig",
    "PhysicsObject",
    "PhysicsResult",
    "SupportConfig",
    "estimate_floor",
    "export_preset",
    "floor_mesh",
    "physics_preset",
    "reprojection_change",
    "run_physics",
]
