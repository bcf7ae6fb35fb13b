"""Physically plausible scenes: the floor, support and gravity, no interpenetration, and the
simulator files (MJCF for MuJoCo, URDF for pybullet).

``run_physics`` is the stage that the reconstruction runs after ``align``
(:mod:`mirascene.physics.stage`); ``estimate_floor``, ``settle`` and ``resolve_overlaps`` are its
steps, one module each, with their configs in :mod:`mirascene.physics.config`.
"""

from mirascene import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "config": (
            "ExportConfig",
            "FloorConfig",
            "PenetrationConfig",
            "PhysicsConfig",
            "SupportConfig",
            "export_preset",
            "physics_preset",
        ),
        "floor": (
            "estimate_floor",
            "floor_mesh",
        ),
        "stage": (
            "reprojection_change",
            "run_physics",
        ),
        "types": (
            "FLOOR",
            "Adjustment",
            "Floor",
            "PhysicsObject",
            "PhysicsResult",
        ),
    },
)
