"""Coloured primitives for the procedural asset library (metric, Z-up, floor at ``z = 0``).

Thin wrappers over ``trimesh.creation`` that place a part by its extents and position, a
surface-of-revolution helper for vessels, and the seeded material palette. Every part is a
closed mesh with outward-facing triangles (positive signed volume).
"""

from __future__ import annotations

import numpy as np
import trimesh

Part = tuple[trimesh.Trimesh, np.ndarray]
"""One primitive and its ``(4,)`` uint8 RGBA colour."""

PALETTE: dict[str, tuple[tuple[int, int, int], ...]] = {
    "wood": ((133, 94, 66), (181, 136, 99), (222, 184, 135), (92, 64, 51), (160, 120, 90)),
    "metal": ((170, 170, 175), (90, 90, 95), (40, 40, 42), (200, 190, 160)),
    "fabric": ((70, 90, 140), (150, 60, 60), (110, 130, 90), (200, 190, 170), (90, 90, 100)),
    "ceramic": ((235, 235, 230), (200, 80, 60), (60, 110, 160), (240, 210, 120), (90, 150, 130)),
    "glass": ((110, 160, 120), (140, 90, 50), (120, 150, 190), (210, 220, 225)),
    "plastic": ((220, 60, 50), (40, 120, 200), (250, 200, 40), (30, 30, 30), (240, 240, 240)),
    "paper": ((196, 164, 120), (180, 150, 105), (215, 195, 160)),
    "leaf": ((60, 120, 50), (90, 150, 60), (40, 90, 45)),
    "linen": ((245, 245, 240), (225, 230, 240), (240, 225, 215)),
}
"""Base colours per material group; each part draws one and jitters it by a few levels."""


def colour(rng: np.random.Generator, group: str) -> np.ndarray:
    """``(4,)`` uint8 RGBA: a base colour of ``group`` in :data:`PALETTE`, jittered, opaque."""
    base = np.asarray(PALETTE[group][rng.integers(len(PALETTE[group]))], dtype=np.float64)
    rgb = np.clip(base + rng.uniform(-12.0, 12.0, 3), 0, 255)
    return np.append(np.round(rgb), 255).astype(np.uint8)


def oriented(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Flip the winding of a closed part whose signed volume is negative (inward-facing)."""
    if mesh.is_watertight and mesh.volume < 0:
        mesh.invert()
    return mesh


def box(size, centre) -> trimesh.Trimesh:
    """Axis-aligned box of extents ``size (3,)`` centred at ``centre (3,)``."""
    return trimesh.creation.box(
        extents=size, transform=trimesh.transformations.translation_matrix(centre)
    )


def cyl(radius: float, z0: float, z1: float, xy=(0.0, 0.0), sections: int = 24) -> trimesh.Trimesh:
    """Vertical cylinder from ``z0`` to ``z1`` about the axis through ``xy``."""
    return rod((xy[0], xy[1], z0), (xy[0], xy[1], z1), radius, sections)


def rod(a, b, radius: float, sections: int = 16) -> trimesh.Trimesh:
    """Cylinder of ``radius`` along the segment ``a -> b``."""
    return trimesh.creation.cylinder(
        radius, segment=np.array([a, b], dtype=np.float64), sections=sections
    )


def sphere(radius, centre, subdivisions: int = 2) -> trimesh.Trimesh:
    """Sphere, or an axis-aligned ellipsoid when ``radius`` is ``(3,)``."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    m.apply_scale(np.broadcast_to(np.asarray(radius, dtype=np.float64), (3,)))
    m.apply_translation(centre)
    return m


def capsule(length: float, radius: float, centre, axis: str = "z") -> trimesh.Trimesh:
    """Capsule of total ``length`` (caps included) along ``axis`` centred at ``centre``."""
    m = trimesh.creation.capsule(
        height=max(length - 2 * radius, 1e-6), radius=radius, count=[16, 16]
    )
    if axis != "z":
        m.apply_transform(
            trimesh.transformations.rotation_matrix(
                np.pi / 2, [0, 1, 0] if axis == "x" else [1, 0, 0]
            )
        )
    m.apply_translation(centre)
    return m


def revolve(profile, sections: int = 32) -> trimesh.Trimesh:
    """Surface of revolution about +Z of a closed ``(r, z)`` profile (axis-ended or a loop)."""
    return oriented(
        trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=sections)
    )


def shell_profile(radii, heights, wall: float, floor: float) -> list[tuple[float, float]]:
    """Closed ``(r, z)`` profile of an open-topped vessel: outer wall up, inner wall down.

    ``radii`` / ``heights`` sample the outer wall from the base (``heights[0] = 0``) to the rim.
    """
    outer = [(0.0, 0.0), *zip(radii, heights)]
    inner = [(max(r - wall, 1e-3), max(z, floor)) for r, z in zip(radii[::-1], heights[::-1])]
    return [*outer, *inner, (0.0, floor)]


def legs(
    rng, half_x: float, half_y: float, height: float, inset: float, wood: np.ndarray
) -> list[Part]:
    """Four legs under the corners of a ``2 half_x x 2 half_y`` top, square or round."""
    t = rng.uniform(0.025, 0.045)
    round_legs = rng.random() < 0.5
    parts = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * (half_x - inset), sy * (half_y - inset)
            leg = (
                cyl(t * 0.6, 0.0, height, (x, y), 12)
                if round_legs
                else box((t, t, height), (x, y, height / 2))
            )
            parts.append((leg, wood))
    return parts


__all__ = [
    "PALETTE",
    "Part",
    "box",
    "capsule",
    "colour",
    "cyl",
    "legs",
    "oriented",
    "revolve",
    "rod",
    "shell_profile",
    "sphere",
]
