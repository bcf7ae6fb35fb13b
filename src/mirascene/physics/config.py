"""The physics stage's configs, one per concern, with presets.

``paper`` is for full-resolution scenes, ``tiny`` keeps every mechanism at sizes that run on two
CPU cores in a fraction of a second per scene. Each field's docstring is its ``--help`` text
(:func:`mirascene.config.field_docs`). Lengths relative to the *scene size* are fractions of the
diagonal of the box holding the valid points of the object masks (1st to 99th percentile per
axis).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from mirascene.config import check_preset, require


@dataclass(frozen=True)
class FloorConfig:
    """The supporting plane, fitted to the scene point map (:mod:`mirascene.physics.floor`)."""

    threshold: float = 0.02
    """RANSAC inlier distance as a fraction of the scene size."""
    iterations: int = 1000
    """Most three-point samples drawn (the early stop usually ends sooner)."""
    seed: int = 0
    """Seed of the sampling (the fit is deterministic for a seed)."""
    mask_margin: int = 2
    """Pixels around every object mask that are never floor pixels (dilation radius)."""
    min_pixels: int = 50
    """Fewer candidate floor pixels (or inliers) than this: no floor."""
    min_inlier_share: float = 0.2
    """The plane must hold at least this share of the candidate pixels to count as the floor."""
    max_points: int = 20000
    """Candidate pixels are subsampled uniformly to at most this many."""

    def __post_init__(self) -> None:
        require(self, "threshold", 0 < self.threshold < 1, "must be in (0, 1)")
        require(self, "iterations", self.iterations >= 1, "must be >= 1")
        require(self, "mask_margin", self.mask_margin >= 0, "must be >= 0")
        require(self, "min_pixels", self.min_pixels >= 3, "must be >= 3")
        require(self, "min_inlier_share", 0 <= self.min_inlier_share <= 1, "must be in [0, 1]")
        require(self, "max_points", self.max_points >= 3, "must be >= 3")


@dataclass(frozen=True)
class SupportConfig:
    """Gravity and support (:mod:`mirascene.physics.support`)."""

    contact_tolerance: float = 0.15
    """An object rests on the floor or on an object below when its gap to it is below this
    fraction of its own height (a sunk object always rests on the floor)."""
    max_upright_deg: float = 12.0
    """A supported object is turned upright (canonical +Z along the floor normal) only when its
    tilt is at most this, in degrees."""
    max_residual_increase: float = 0.25
    """The upright refit is kept only when the RMS residual of the fit's inliers grows by at
    most this fraction of the fit's inlier threshold."""

    def __post_init__(self) -> None:
        require(self, "contact_tolerance", self.contact_tolerance >= 0, "must be >= 0")
        require(self, "max_upright_deg", 0 <= self.max_upright_deg <= 90, "must be in [0, 90]")
        require(self, "max_residual_increase", self.max_residual_increase >= 0, "must be >= 0")


@dataclass(frozen=True)
class PenetrationConfig:
    """Resolving overlaps between objects (:mod:`mirascene.physics.penetration`)."""

    resolution: int = 64
    """Objects are solid occupancy grids of this many voxels per side of the canonical cube."""
    max_overlap: float = 0.0005
    """A pair overlaps when the shared volume exceeds this fraction of the smaller object."""
    directions: int = 16
    """Translation directions tried per pair (in the floor plane for supported objects)."""
    max_translation: float = 0.3
    """Longest translation tried, as a fraction of the larger object's size; beyond it, scale."""
    min_scale: float = 0.8
    """The smallest scale factor the last resort may apply to an object."""
    rounds: int = 4
    """Passes over all pairs (a move may create a new overlap)."""
    max_points: int = 6000
    """Surface points per object used in the overlap tests (subsampled uniformly)."""

    def __post_init__(self) -> None:
        require(self, "resolution", self.resolution >= 8, "must be >= 8")
        require(self, "max_overlap", 0 <= self.max_overlap < 1, "must be in [0, 1)")
        require(self, "directions", self.directions >= 4, "must be >= 4")
        require(self, "max_translation", self.max_translation > 0, "must be > 0")
        require(self, "min_scale", 0 < self.min_scale <= 1, "must be in (0, 1]")
        require(self, "rounds", self.rounds >= 1, "must be >= 1")
        require(self, "max_points", self.max_points >= 100, "must be >= 100")


@dataclass(frozen=True)
class ExportConfig:
    """The simulator files of ``mira-scene export`` (:mod:`mirascene.physics.mjcf`, ``urdf``)."""

    density: float = 500.0
    """Density of every object in kg / m^3 (scene units taken as metres): mass = density x
    volume (of the closed mesh when it is one body, else of its filled voxels)."""
    max_convex_hulls: int = 8
    """Most convex parts per object from the convex decomposition (CoACD)."""
    coacd_threshold: float = 0.08
    """CoACD's concavity threshold (lower: more, tighter parts)."""
    friction: float = 1.0
    """Sliding friction coefficient of every contact."""
    floor_size: float = 20.0
    """Half side of the static floor plane, in scene units."""
    seed: int = 0
    """Seed of the convex decomposition."""

    def __post_init__(self) -> None:
        require(self, "density", self.density > 0, "must be > 0")
        require(self, "max_convex_hulls", self.max_convex_hulls >= 1, "must be >= 1")
        require(self, "coacd_threshold", 0.01 <= self.coacd_threshold <= 1, "must be in [0.01, 1]")
        require(self, "friction", self.friction >= 0, "must be >= 0")
        require(self, "floor_size", self.floor_size > 0, "must be > 0")


@dataclass(frozen=True)
class PhysicsConfig:
    """The physics stage after ``align``: floor, support and gravity, no interpenetration."""

    enabled: bool = True
    """Run the stage (``--no-physics`` leaves every pose as fitted)."""
    floor: FloorConfig = field(default_factory=FloorConfig)
    """The supporting plane."""
    support: SupportConfig = field(default_factory=SupportConfig)
    """Gravity and support."""
    penetration: PenetrationConfig = field(default_factory=PenetrationConfig)
    """Overlaps between objects."""


def physics_preset(name: str = "paper") -> PhysicsConfig:
    """``paper``: 64^3 solids, 16 directions; ``tiny``: 32^3 solids, 12 directions."""
    check_preset(name)
    if name == "tiny":
        pen = PenetrationConfig(resolution=32, directions=12, max_points=3000)
        return PhysicsConfig(floor=FloorConfig(max_points=5000), penetration=pen)
    return PhysicsConfig()


def export_preset(name: str = "paper") -> ExportConfig:
    """``paper``: up to 8 convex parts per object; ``tiny``: up to 4, a coarser threshold."""
    check_preset(name)
    if name == "tiny":
        return ExportConfig(max_convex_hulls=4, coacd_threshold=0.15)
    return ExportConfig()


__all__ = [
    "ExportConfig",
    "FloorConfig",
    "PenetrationConfig",
    "PhysicsConfig",
    "SupportConfig",
    "export_preset",
    "physics_preset",
]
