"""``mira-scene export``'s work: a reconstruction folder to simulator files.

The objects are the ``object_NNN`` nodes of ``scene.glb`` (at their adjusted poses when stage
``physics`` ran), the floor is the one ``poses.json`` records (``physics.floor``), or a fallback
under the scene when there is none (:func:`mirascene.physics.collision.fallback_floor`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from mirascene.formats.glb import read_scene_glb
from mirascene.physics.collision import SimScene, sim_scene
from mirascene.physics.config import ExportConfig
from mirascene.physics.mjcf import write_mjcf
from mirascene.physics.types import Floor
from mirascene.physics.urdf import write_urdf


@dataclass(frozen=True)
class Exported:
    """What :func:`export_folder` wrote."""

    mjcf: Path | None
    """``DEST/mjcf/scene.xml``, or None."""
    urdf: Path | None
    """``DEST/urdf/scene.json``, or None."""
    objects: int
    floor: str
    """``fitted`` (the floor of the physics stage) or ``fallback``."""


def read_floor(folder: str | os.PathLike) -> Floor | None:
    """The floor that ``folder/poses.json`` records (any entry's ``physics.floor``), or None."""
    path = Path(folder) / "poses.json"
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: unreadable ({err})") from None
    for entry in doc.values() if isinstance(doc, dict) else ():
        floor = entry.get("physics", {}).get("floor") if isinstance(entry, dict) else None
        if floor:
            try:
                return Floor.from_dict(floor)
            except (KeyError, TypeError, ValueError) as err:
                raise ValueError(f"{path}: bad floor record ({err})") from None
    return None


def load_sim_scene(folder: str | os.PathLike, config: ExportConfig | None = None) -> SimScene:
    """The :class:`SimScene` of a reconstruction folder (module docstring)."""
    folder = Path(folder)
    glb = folder / "scene.glb"
    if not glb.is_file():
        raise ValueError(f"{glb}: no such file (is {folder} a reconstruction folder?)")
    objects = read_scene_glb(glb)
    floor = read_floor(folder)
    return sim_scene(
        [o.name for o in objects],
        [o.mesh for o in objects],
        [o.pose for o in objects],
        floor,
        config,
    )


def export_folder(
    folder: str | os.PathLike,
    dest: str | os.PathLike,
    *,
    mjcf: bool = True,
    urdf: bool = True,
    config: ExportConfig | None = None,
) -> Exported:
    """Write ``DEST/mjcf/`` and / or ``DEST/urdf/`` for the reconstruction ``folder``."""
    scene = load_sim_scene(folder, config)
    dest = Path(dest)
    m = write_mjcf(dest / "mjcf", scene) if mjcf else None
    u = write_urdf(dest / "urdf", scene) if urdf else None
    fitted = read_floor(folder)
    kind = "fitted" if fitted is not None and fitted.ok else "fallback"
    return Exported(m, u, len(scene.bodies), kind)


__all__ = ["Exported", "export_folder", "load_sim_scene", "read_floor"]
