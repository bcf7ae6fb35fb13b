"""A scene as URDF files for pybullet: a static floor and one URDF per object.

::

    DIR/floor.urdf                  a static box whose top face is the floor z = 0 (mass 0)
    DIR/object_NNN.urdf             one link: inertial at the centre of mass, visual, collisions
    DIR/meshes/object_NNN.obj, object_NNN_cJ.obj   the visual mesh and the convex parts
    DIR/scene.json                  {"floor": "floor.urdf", "objects": ["object_000.urdf", ...]}

URDF describes one tree of links, so free objects are one file each; every file is placed as
written (``pybullet.loadURDF(path)`` with the default base pose): the meshes are in the floor
frame relative to the link origin, the body's centre of mass, which is the link origin's place
in the floor frame (``basePosition`` of :func:`object_base`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from mirascene.formats.atomic import write_text_atomic
from mirascene.physics.collision import Body, SimScene
from mirascene.physics.mjcf import write_obj

SCENE = "scene.json"


def _v(x) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(x))


def object_urdf(body: Body, friction: float) -> str:
    """The URDF text of one body: its link origin at its centre of mass (written in ``xyz``
    of every element, so the file loads in place)."""
    name, p, i = body.name, body.position, body.inertia
    collisions = "\n".join(
        f'    <collision><origin xyz="{_v(p)}"/><geometry><mesh filename="meshes/{name}_c{j}.obj"/>'
        "</geometry></collision>"
        for j in range(len(body.parts))
    )
    return "\n".join(
        [
            f'<robot name="{name}">',
            f'  <link name="{name}">',
            f'    <contact><lateral_friction value="{friction:.9g}"/></contact>',
            "    <inertial>",
            f'      <origin xyz="{_v(p)}"/>',
            f'      <mass value="{body.mass:.9g}"/>',
            f'      <inertia ixx="{i[0, 0]:.9g}" ixy="{i[0, 1]:.9g}" ixz="{i[0, 2]:.9g}" '
            f'iyy="{i[1, 1]:.9g}" iyz="{i[1, 2]:.9g}" izz="{i[2, 2]:.9g}"/>',
            "    </inertial>",
            f'    <visual><origin xyz="{_v(p)}"/><geometry><mesh filename="meshes/{name}.obj"/>'
            "</geometry></visual>",
            collisions,
            "  </link>",
            "</robot>",
            "",
        ]
    )


def floor_urdf(half: float, friction: float) -> str:
    """A static (mass 0) box ``2 half x 2 half x 0.2`` whose top face is ``z = 0``."""
    box = f'<geometry><box size="{2 * half:.9g} {2 * half:.9g} 0.2"/></geometry>'
    return "\n".join(
        [
            '<robot name="floor">',
            '  <link name="floor">',
            f'    <contact><lateral_friction value="{friction:.9g}"/></contact>',
            '    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" '
            'izz="0"/></inertial>',
            f'    <visual><origin xyz="0 0 -0.1"/>{box}</visual>',
            f'    <collision><origin xyz="0 0 -0.1"/>{box}</collision>',
            "  </link>",
            "</robot>",
            "",
        ]
    )


def write_urdf(folder: str | os.PathLike, scene: SimScene) -> Path:
    """Write ``scene`` as URDF files into ``folder`` (module docstring); returns ``scene.json``."""
    out = Path(folder)
    cfg = scene.config
    write_text_atomic(out / "floor.urdf", floor_urdf(cfg.floor_size, cfg.friction))
    files = []
    for body in scene.bodies:
        write_obj(out / "meshes" / f"{body.name}.obj", body.visual)
        for j, part in enumerate(body.parts):
            write_obj(out / "meshes" / f"{body.name}_c{j}.obj", part)
        write_text_atomic(out / f"{body.name}.urdf", object_urdf(body, cfg.friction))
        files.append(f"{body.name}.urdf")
    doc = {"floor": "floor.urdf", "objects": files, "gravity": [0.0, 0.0, -9.81]}
    write_text_atomic(out / SCENE, json.dumps(doc, indent=2))
    return out / SCENE


__all__ = ["SCENE", "floor_urdf", "object_urdf", "write_urdf"]
