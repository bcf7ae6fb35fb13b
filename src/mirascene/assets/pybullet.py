"""Mesh assets shipped with ``pybullet_data`` (Bullet Physics, zlib licence).

``pybullet_data`` is located at run time with ``importlib.util.find_spec`` (pybullet itself is
never imported). Two kinds of asset are listed:

* named objects (:data:`NAMED_OBJECTS`): the duck, teddy, bunny, lego brick, mug, tables, tray,
  torus, balls, the Kiva shelf and a few toys, each with the up axis of the file as loaded
  (checked by eye: the duck, teddy, torus and Kiva pod meshes are Y-up). Collision-only
  duplicates (``*_vhacd.obj``, ``mug_col.obj``) are skipped where a visual mesh exists; the
  teddy ships only as a convex decomposition (``teddy2_VHACD_CHs.obj``), which is used.
* the 1000 procedural blobs ``random_urdfs/NNN/NNN.urdf`` (family ``random_urdf``).

Where an object's geometry is assembled by its URDF (the tables are unit cubes scaled into a top
and legs; the Jenga block is a scaled cube; the lego brick is rotated upright) the URDF is
loaded: every ``<visual>`` of its one link is placed by its ``<origin>`` (``rpy`` is URDF's
fixed-axis roll-pitch-yaw, ``R = Rz(yaw) Ry(pitch) Rx(roll)``) and scaled, and parts without an
image texture take the URDF material colour (else the OBJ material's diffuse colour).
"""

from __future__ import annotations

import importlib.util
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from mirascene.assets.files import read_mesh
from mirascene.assets.normalize import UpAxis, normalize_mesh
from mirascene.assets.types import Asset

LICENCE = "zlib (pybullet_data, Bullet Physics)"
SOURCE = "pybullet"
RANDOM_FAMILY = "random_urdf"


@dataclass(frozen=True)
class AssetRef:
    """A listed, not yet loaded, pybullet asset."""

    name: str
    """``pybullet/<object>`` or ``pybullet/random_urdf/NNN``."""
    family: str
    """Category for held-out splits (the object name, a shared category, or ``random_urdf``)."""
    source: str
    licence: str
    path: Path
    """The file loaded: a mesh (``.obj``, ``.stl``) or a single-link ``.urdf``."""
    up: UpAxis
    """Up axis of ``path`` as loaded."""


NAMED_OBJECTS: tuple[tuple[str, str, tuple[tuple[str, UpAxis], ...]], ...] = (
    ("bunny", "bunny", (("bunny.obj", "z"),)),
    ("concave_box", "concave_box", (("toys/concave_box.obj", "z"),)),
    ("cube", "cube", (("cube.obj", "z"),)),
    ("domino", "domino", (("domino/domino.obj", "z"),)),
    ("duck", "duck", (("duck.obj", "y"),)),
    ("jenga", "block", (("jenga/jenga.urdf", "z"),)),
    ("kiva_shelf", "shelf", (("kiva_shelf/meshes/pod_lowres.stl", "y"),)),
    ("lego", "lego", (("lego/lego.urdf", "z"), ("lego/lego.obj", "y"))),
    ("mug", "mug", (("objects/mug.urdf", "z"), ("objects/mug.obj", "z"), ("urdf/mug.obj", "z"))),
    ("shape_sorter", "shape_sorter", (("toys/shape_sorter.obj", "z"),)),
    ("soccerball", "ball", (("soccerball.obj", "z"),)),
    ("sphere", "ball", (("textured_sphere_smooth.obj", "z"), ("sphere_smooth.obj", "z"))),
    ("table", "table", (("table/table.urdf", "z"),)),
    ("table_square", "table", (("table_square/table_square.urdf", "z"),)),
    (
        "teddy",
        "teddy",
        (("teddy.obj", "y"), ("teddy_vhacd.urdf", "y"), ("teddy2_VHACD_CHs.obj", "y")),
    ),
    ("torus", "torus", (("torus/torus_textured.obj", "y"),)),
    ("toy_cylinder", "toy_block", (("toys/cylinder.obj", "z"),)),
    ("toy_prism", "toy_block", (("toys/prism.obj", "z"),)),
    ("traffic_cone", "cone", (("racecar/meshes/cone.obj", "z"),)),
    ("tray", "tray", (("tray/tray_textured.obj", "z"),)),
)
"""``(name, family, candidates)``: the first candidate ``(relative path, up)`` that exists is used.
Families shared with the procedural library (table, shelf, mug) are deliberate: a held-out
category then stays held out across sources."""


def pybullet_data_dir() -> Path | None:
    """The installed ``pybullet_data`` directory, or None when it is not installed."""
    try:
        spec = importlib.util.find_spec("pybullet_data")
    except (ImportError, ValueError):
        return None
    if spec is None:
        return None
    if spec.submodule_search_locations:
        root = Path(next(iter(spec.submodule_search_locations)))
    elif spec.origin:
        root = Path(spec.origin).parent
    else:
        return None
    return root if root.is_dir() else None


def pybullet_unavailable_reason(data_dir: str | os.PathLike | None = None) -> str | None:
    """Why :func:`pybullet_assets` would list nothing, or None when assets are available."""
    root = Path(data_dir) if data_dir is not None else pybullet_data_dir()
    if root is None:
        return "pybullet_data is not installed (pip install pybullet provides it)"
    if not root.is_dir():
        return f"{root}: not a directory"
    if not _named_refs(root) and not _random_refs(root):
        return f"{root}: holds none of the known pybullet_data meshes"
    return None


def _named_refs(root: Path) -> list[AssetRef]:
    refs = []
    for name, family, candidates in NAMED_OBJECTS:
        for rel, up in candidates:
            if (root / rel).is_file():
                refs.append(AssetRef(f"{SOURCE}/{name}", family, SOURCE, LICENCE, root / rel, up))
                break
    return refs


def _random_refs(root: Path) -> list[AssetRef]:
    base = root / "random_urdfs"
    if not base.is_dir():
        return []
    refs = []
    for d in sorted(base.iterdir()):
        for f in (d / f"{d.name}.urdf", d / f"{d.name}.obj"):
            if f.is_file():
                name = f"{SOURCE}/{RANDOM_FAMILY}/{d.name}"
                refs.append(AssetRef(name, RANDOM_FAMILY, SOURCE, LICENCE, f, "z"))
                break
    return refs


def pybullet_assets(data_dir: str | os.PathLike | None = None) -> list[AssetRef]:
    """Every listed asset (named objects first, then the random blobs in numeric order).

    Args:
        data_dir: a ``pybullet_data`` directory; None finds the installed one.

    Returns:
        The references, or ``[]`` when pybullet_data is missing
        (:func:`pybullet_unavailable_reason` says why).
    """
    root = Path(data_dir) if data_dir is not None else pybullet_data_dir()
    if root is None or not root.is_dir():
        return []
    return _named_refs(root) + _random_refs(root)


def _floats(text: str | None, default: tuple[float, ...]) -> np.ndarray:
    return np.array([float(v) for v in text.split()] if text else default, dtype=np.float64)


def _has_image(mesh: trimesh.Trimesh) -> bool:
    return getattr(getattr(mesh.visual, "material", None), "image", None) is not None


def _plain(mesh: trimesh.Trimesh, rgba: np.ndarray | None) -> trimesh.Trimesh:
    """Replace an image-less visual by vertex colours: ``rgba`` (0..1), else the material's."""
    if _has_image(mesh):
        return mesh
    if rgba is None:
        main = getattr(getattr(mesh.visual, "material", None), "main_color", None)
        if main is None:
            return mesh
        colour = np.asarray(main, dtype=np.uint8)
    else:
        colour = np.round(np.clip(rgba, 0.0, 1.0) * 255).astype(np.uint8)
    mesh.visual = trimesh.visual.ColorVisuals(
        mesh, vertex_colors=np.tile(colour, (len(mesh.vertices), 1))
    )
    return mesh


def _urdf_geometry(geom: ET.Element, base: Path) -> trimesh.Trimesh:
    child = next(iter(geom), None)
    if child is None:
        raise ValueError("empty <geometry>")
    if child.tag == "mesh":
        mesh = read_mesh(base / child.attrib["filename"])
        mesh.apply_scale(_floats(child.get("scale"), (1.0, 1.0, 1.0)))
        return mesh
    if child.tag == "box":
        return trimesh.creation.box(extents=_floats(child.get("size"), ()))
    if child.tag == "cylinder":
        return trimesh.creation.cylinder(
            float(child.attrib["radius"]), float(child.attrib["length"])
        )
    if child.tag == "sphere":
        return trimesh.creation.icosphere(3, float(child.attrib["radius"]))
    raise ValueError(f"unsupported URDF geometry <{child.tag}>")


def urdf_visual_mesh(path: str | os.PathLike) -> trimesh.Trimesh:
    """The visual geometry of a single-link URDF as one mesh, in the URDF's (Z-up) frame.

    Raises:
        ValueError: naming the file, for an unreadable URDF, more than one link with visuals,
            or an unsupported geometry.
    """
    p = Path(path)
    try:
        robot = ET.parse(p).getroot()
    except (OSError, ET.ParseError) as err:
        raise ValueError(f"{p}: not a readable URDF ({err})") from err
    colours = {
        m.get("name"): _floats(m.find("color").get("rgba"), (1, 1, 1, 1))
        for m in robot.iter("material")
        if m.find("color") is not None and m.get("name")
    }
    links = [link for link in robot.findall("link") if link.find("visual") is not None]
    if len(links) != 1:
        raise ValueError(f"{p}: expected one link with visuals, found {len(links)}")
    parts = []
    for visual in links[0].findall("visual"):
        try:
            mesh = _urdf_geometry(visual.find("geometry"), p.parent)
        except (KeyError, ValueError) as err:
            raise ValueError(f"{p}: {err}") from err
        origin = visual.find("origin")
        rpy = _floats(origin.get("rpy") if origin is not None else None, (0.0, 0.0, 0.0))
        xyz = _floats(origin.get("xyz") if origin is not None else None, (0.0, 0.0, 0.0))
        pose = trimesh.transformations.euler_matrix(*rpy, axes="sxyz")
        pose[:3, 3] = xyz
        mesh.apply_transform(pose)
        material = visual.find("material")
        rgba = None
        if material is not None:
            c = material.find("color")
            rgba = (
                _floats(c.get("rgba"), (1, 1, 1, 1))
                if c is not None
                else colours.get(material.get("name"))
            )
        parts.append(_plain(mesh, rgba))
    return parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)


def load_asset(ref: AssetRef, margin: float = 0.02) -> Asset:
    """Load and normalise a listed asset (textures kept where the OBJ's material has an image).

    Raises:
        ValueError: naming the file, when it is missing or unreadable.
    """
    try:
        if ref.path.suffix.lower() == ".urdf":
            mesh = urdf_visual_mesh(ref.path)
        else:
            mesh = _plain(read_mesh(ref.path), None)
        mesh = normalize_mesh(mesh, margin, ref.up)
    except ValueError as err:
        raise ValueError(err if str(ref.path) in str(err) else f"{ref.path}: {err}") from err
    except Exception as err:  # malformed URDF attributes, degenerate meshes
        raise ValueError(f"{ref.path}: cannot load ({type(err).__name__}: {err})") from err
    return Asset(ref.name, ref.family, ref.source, ref.licence, mesh)


__all__ = [
    "LICENCE",
    "NAMED_OBJECTS",
    "RANDOM_FAMILY",
    "AssetRef",
    "load_asset",
    "pybullet_assets",
    "pybullet_data_dir",
    "pybullet_unavailable_reason",
    "urdf_visual_mesh",
]
