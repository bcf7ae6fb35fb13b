"""Drop the exported scene into the simulators and measure how far its objects move.

A physically plausible static scene stays still under gravity: after ``seconds`` of simulation
each object's centre of mass has moved by ``|p(T) - p(0)|`` and its orientation has turned by
the angle of ``R(0)^T R(T)``. MuJoCo (:func:`simulate_mjcf`) and pybullet
(:func:`simulate_urdf`) are optional dependencies (the ``physics`` extra), imported here only.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mirascene.geometry.transforms import quaternion_to_matrix, rotation_angle


@dataclass(frozen=True)
class Drift:
    """How far each body moved in a simulation."""

    names: tuple[str, ...]
    translation: tuple[float, ...]
    """Per body, ``|p(T) - p(0)|`` of its centre of mass (scene units)."""
    rotation_deg: tuple[float, ...]
    """Per body, the angle turned, degrees."""
    seconds: float

    @property
    def max_translation(self) -> float:
        return max(self.translation, default=0.0)

    @property
    def max_rotation_deg(self) -> float:
        return max(self.rotation_deg, default=0.0)

    @property
    def mean_translation(self) -> float:
        return float(np.mean(self.translation)) if self.translation else 0.0


def _drift(names, p0, q0, p1, q1, seconds) -> Drift:
    """Drift from positions ``(K, 3)`` and quaternions ``(K, 4)`` (w, x, y, z)."""
    r0, r1 = quaternion_to_matrix(np.asarray(q0)), quaternion_to_matrix(np.asarray(q1))
    t = np.linalg.norm(np.asarray(p1) - np.asarray(p0), axis=1)
    a = np.degrees(rotation_angle(r0, r1))
    return Drift(tuple(names), tuple(map(float, t)), tuple(map(float, a)), float(seconds))


def simulate_mjcf(model: str | os.PathLike, seconds: float = 2.0) -> Drift:
    """Load an MJCF file in MuJoCo, step it for ``seconds``, return the free bodies' drift."""
    import mujoco

    m = mujoco.MjModel.from_xml_path(str(model))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    bodies = [b for b in range(1, m.nbody) if m.body_jntnum[b] > 0]
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
    p0, q0 = d.xipos[bodies].copy(), d.xquat[bodies].copy()
    for _ in range(round(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
    return _drift(names, p0, q0, d.xipos[bodies], d.xquat[bodies], seconds)


def simulate_urdf(folder: str | os.PathLike, seconds: float = 2.0, hz: int = 240) -> Drift:
    """Load the URDF scene of ``folder`` (its ``scene.json``) in pybullet (no GUI), step it for
    ``seconds`` at ``hz``, return the objects' drift."""
    import pybullet as pb

    folder = Path(folder)
    doc = json.loads((folder / "scene.json").read_text(encoding="utf-8"))
    client = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(*doc.get("gravity", (0.0, 0.0, -9.81)), physicsClientId=client)
        pb.setTimeStep(1.0 / hz, physicsClientId=client)
        pb.loadURDF(str(folder / doc["floor"]), useFixedBase=True, physicsClientId=client)
        ids = [pb.loadURDF(str(folder / f), physicsClientId=client) for f in doc["objects"]]

        def state():
            poses = [pb.getBasePositionAndOrientation(i, physicsClientId=client) for i in ids]
            p = np.array([x[0] for x in poses]).reshape(-1, 3)
            q = np.array([[x[1][3], *x[1][:3]] for x in poses]).reshape(-1, 4)  # to (w, x, y, z)
            return p, q

        p0, q0 = state()
        for _ in range(round(seconds * hz)):
            pb.stepSimulation(physicsClientId=client)
        p1, q1 = state()
    finally:
        pb.disconnect(client)
    names = [Path(f).stem for f in doc["objects"]]
    return _drift(names, p0, q0, p1, q1, seconds)


__all__ = ["Drift", "simulate_mjcf", "simulate_urdf"]
