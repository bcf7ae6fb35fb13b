"""A scene as a MuJoCo MJCF model: a static floor plane, one free body per object.

::

    DIR/scene.xml                   the model (gravity -z, the floor z = 0 of the floor frame)
    DIR/meshes/object_NNN.obj       the visual mesh (no collisions, group 1)
    DIR/meshes/object_NNN_cJ.obj    convex collision parts (group 3)

Each body sits at its centre of mass with a free joint and an explicit inertial (mass and the
full inertia tensor of :mod:`mirascene.physics.collision`); ``inertiafromgeom`` is off, so the
geoms carry shape only. Load it with ``mujoco.MjModel.from_xml_path(DIR / "scene.xml")``.
"""

from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from mirascene.formats.atomic import write_bytes_atomic, write_text_atomic
from mirascene.physics.collision import SimScene

MODEL = "scene.xml"


def _v(x) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(x))


def write_obj(path: Path, mesh) -> None:
    """A mesh as a Wavefront OBJ (vertices and faces only), atomically."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64) + 1
    lines = [f"v {a:.9g} {b:.9g} {c:.9g}" for a, b, c in v]
    lines += [f"f {a} {b} {c}" for a, b, c in f]
    write_bytes_atomic(path, ("\n".join(lines) + "\n").encode("ascii"))


def write_mjcf(folder: str | os.PathLike, scene: SimScene) -> Path:
    """Write ``scene`` as ``folder/scene.xml`` and its meshes; returns the model's path."""
    out = Path(folder)
    cfg = scene.config
    assets, bodies = [], []
    for body in scene.bodies:
        name = body.name
        write_obj(out / "meshes" / f"{name}.obj", body.visual)
        assets.append(f'    <mesh name={quoteattr(name)} file="{name}.obj"/>')
        geoms = []
        for j, part in enumerate(body.parts):
            write_obj(out / "meshes" / f"{name}_c{j}.obj", part)
            assets.append(f'    <mesh name="{name}_c{j}" file="{name}_c{j}.obj"/>')
            geoms.append(
                f'      <geom name="{name}_c{j}" type="mesh" mesh="{name}_c{j}" group="3" '
                f'rgba="0.4 0.6 0.9 0.3"/>'
            )
        i = body.inertia
        full = _v([i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]])
        bodies.append(
            "\n".join(
                [
                    f'    <body name={quoteattr(name)} pos="{_v(body.position)}">',
                    f'      <freejoint name="{name}_joint"/>',
                    f'      <inertial pos="0 0 0" mass="{body.mass:.9g}" fullinertia="{full}"/>',
                    *geoms,
                    f'      <geom name="{name}_visual" type="mesh" mesh={quoteattr(name)} '
                    'contype="0" conaffinity="0" group="1" rgba="0.8 0.8 0.8 1"/>',
                    "    </body>",
                ]
            )
        )
    size = cfg.floor_size
    xml = "\n".join(
        [
            '<mujoco model="mirascene">',
            '  <compiler angle="radian" meshdir="meshes" inertiafromgeom="false"/>',
            '  <option timestep="0.002" gravity="0 0 -9.81"/>',
            f'  <default><geom friction="{cfg.friction:.9g} 0.005 0.0001" condim="3"/></default>',
            "  <asset>",
            *assets,
            "  </asset>",
            "  <worldbody>",
            '    <light pos="0 0 6" dir="0 0 -1" directional="true"/>',
            f'    <geom name="floor" type="plane" size="{size:.9g} {size:.9g} 0.1" '
            'rgba="0.7 0.7 0.7 1"/>',
            *bodies,
            "  </worldbody>",
            "</mujoco>",
            "",
        ]
    )
    write_text_atomic(out / MODEL, xml)
    return out / MODEL


__all__ = ["MODEL", "write_mjcf", "write_obj"]
