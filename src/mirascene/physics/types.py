"""The physics stage's hand-offs: what goes in per object, the floor, the per-object adjustment
and the scene's result. Frames and units are the camera frame of docs/conventions.md."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from mirascene.geometry.types import Sim3

if TYPE_CHECKING:  # trimesh is imported lazily by the stages that need meshes
    import trimesh

FloorSource = Literal["pixels", "mask", "none"]
"""Where the floor pixels came from: outside every object mask, a user's floor mask, none."""
AdjustStatus = Literal["adjusted", "unchanged", "skipped"]
"""``skipped``: the object was not placed (failed fit or no mesh), so nothing was done."""
FLOOR = "floor"
"""The support name of the floor (objects are ``object_NNN``)."""


@dataclass(frozen=True, eq=False)
class PhysicsObject:
    """One placed object as the physics stage takes it."""

    mesh: trimesh.Trimesh
    """Canonical mesh (inside ``[-0.5, 0.5]^3``)."""
    pose: Sim3
    """The fitted canonical-to-camera transform."""
    canonical: np.ndarray | None = None
    """``(N, 3)`` the fit's inlier CCM points (None: no refit is possible)."""
    camera: np.ndarray | None = None
    """``(N, 3)`` their camera points."""
    threshold: float = 0.0
    """The fit's inlier threshold (camera units)."""


@dataclass(frozen=True)
class Floor:
    """The supporting plane ``normal . x + offset = 0`` (camera frame), oriented towards the
    camera (``offset >= 0``)."""

    normal: tuple[float, float, float]
    offset: float
    status: str
    """``ok``, or why there is no floor (``insufficient``, ``degenerate``, ``not a floor``)."""
    source: FloorSource
    candidates: int
    """Candidate floor pixels (after the mask margin)."""
    inliers: int
    """Candidate pixels within the threshold of the plane."""
    threshold: float
    """Inlier distance used (camera units)."""
    scene_size: float
    """Diagonal of the box of the objects' valid points (1st-99th percentile), camera units."""
    rms: float
    """RMS distance of the inliers to the plane."""
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """A point on the plane under the scene (the projection of the inliers' centroid)."""

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """``n . x + d`` of ``(..., 3)`` points: positive above the floor (camera side)."""
        return np.asarray(points, dtype=np.float64) @ np.asarray(self.normal) + self.offset

    def to_dict(self) -> dict:
        return {
            "normal": list(self.normal),
            "offset": self.offset,
            "status": self.status,
            "source": self.source,
            "candidates": self.candidates,
            "inliers": self.inliers,
            "threshold": self.threshold,
            "scene_size": self.scene_size,
            "rms": self.rms,
            "centre": list(self.centre),
        }

    @staticmethod
    def from_dict(d: dict) -> Floor:
        return Floor(
            normal=tuple(float(x) for x in d["normal"]),
            offset=float(d["offset"]),
            status=str(d["status"]),
            source=d["source"],
            candidates=int(d["candidates"]),
            inliers=int(d["inliers"]),
            threshold=float(d["threshold"]),
            scene_size=float(d["scene_size"]),
            rms=float(d["rms"]),
            centre=tuple(float(x) for x in d.get("centre", (0.0, 0.0, 0.0))),
        )


@dataclass(frozen=True, eq=False)
class Adjustment:
    """What the physics stage did to one object."""

    index: int
    status: AdjustStatus
    original: Sim3 | None
    """The fitted pose (None when skipped)."""
    adjusted: Sim3 | None
    """The pose after the stage (the one written to ``scene.glb``)."""
    support: str | None = None
    """``floor``, ``object_NNN`` or None (free-standing / not supported)."""
    gap: float = 0.0
    """Signed gap to the support before the stage (camera units; < 0: sunk into it)."""
    upright: bool = False
    """The object was turned upright (canonical +Z along the floor normal)."""
    rotation_change_deg: float = 0.0
    translation_change: float = 0.0
    """``|t' - t|`` in camera units."""
    scale_change: float = 1.0
    """``s' / s``."""
    reprojection_mean_px: float = 0.0
    """Mean image motion of the object's visible mask pixels, in pixels."""
    reprojection_max_px: float = 0.0
    overlap_after: float = 0.0
    """Largest overlap left with another object, as a fraction of the smaller one's volume."""
    floor: Floor | None = None
    """The scene's floor (the same in every object's record, so a cached stage is whole)."""

    def to_dict(self) -> dict:
        d = {
            "status": self.status,
            "support": self.support,
            "gap": self.gap,
            "upright": self.upright,
            "rotation_change_deg": self.rotation_change_deg,
            "translation_change": self.translation_change,
            "scale_change": self.scale_change,
            "reprojection_mean_px": self.reprojection_mean_px,
            "reprojection_max_px": self.reprojection_max_px,
            "overlap_after": self.overlap_after,
        }
        if self.adjusted is not None:
            d["matrix"] = self.adjusted.matrix.tolist()
            d["scale"] = self.adjusted.scale
            d["rotation"] = self.adjusted.rotation.tolist()
            d["translation"] = self.adjusted.translation.tolist()
        return d

    def to_record(self) -> tuple[dict, dict]:
        """``(arrays, meta)`` for the stage cache (:mod:`mirascene.reconstruction.stages`):
        the poses as arrays (bit-exact), the rest as JSON."""
        arrays = {}
        for name, pose in (("original", self.original), ("adjusted", self.adjusted)):
            if pose is not None:
                arrays[f"{name}_rotation"] = pose.rotation
                arrays[f"{name}_translation"] = pose.translation
        meta = {k: v for k, v in self.to_dict().items() if k not in _POSE_KEYS}
        meta |= {"type": "adjustment", "index": self.index}
        meta |= {f"{n}_scale": p.scale for n, p in self._poses() if p is not None}
        meta["floor"] = None if self.floor is None else self.floor.to_dict()
        return arrays, meta

    @staticmethod
    def from_record(meta: dict, arrays: dict) -> Adjustment:
        """The inverse of :meth:`to_record`."""
        poses = {}
        for name in ("original", "adjusted"):
            if f"{name}_scale" in meta:
                poses[name] = Sim3(
                    meta[f"{name}_scale"], arrays[f"{name}_rotation"], arrays[f"{name}_translation"]
                )
        floor = None if meta.get("floor") is None else Floor.from_dict(meta["floor"])
        fields = {k: meta[k] for k in _SCALARS}
        return Adjustment(
            index=int(meta["index"]),
            original=poses.get("original"),
            adjusted=poses.get("adjusted"),
            floor=floor,
            **fields,
        )

    def _poses(self):
        return (("original", self.original), ("adjusted", self.adjusted))


_POSE_KEYS = ("matrix", "scale", "rotation", "translation")
_SCALARS = (
    "status",
    "support",
    "gap",
    "upright",
    "rotation_change_deg",
    "translation_change",
    "scale_change",
    "reprojection_mean_px",
    "reprojection_max_px",
    "overlap_after",
)


@dataclass(frozen=True, eq=False)
class PhysicsResult:
    """The physics stage's result for a scene: its floor and one adjustment per object."""

    floor: Floor
    adjustments: tuple[Adjustment, ...]

    def pose(self, index: int) -> Sim3 | None:
        """The adjusted pose of object ``index`` (None when it was skipped)."""
        return self.adjustments[index].adjusted


__all__ = ["FLOOR", "Adjustment", "Floor", "PhysicsObject", "PhysicsResult"]
