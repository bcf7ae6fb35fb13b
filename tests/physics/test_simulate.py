"""The simulator files: the hand-made scene after the physics stage loads in MuJoCo (MJCF) and
in pybullet (URDF) and stays still under gravity for 2 s (no object moves more than 1 cm or
turns more than 2 degrees), while the scene as fitted (a box sunk 2 cm, two boxes overlapping)
does not; masses and inertias are the closed forms of a solid box; a non-convex object gets
convex parts from CoACD."""

import mujoco
import numpy as np
import pybullet
import pytest
import trimesh

from mirascene.physics import export_preset
from mirascene.physics.collision import convex_parts, sim_scene
from mirascene.physics.mjcf import write_mjcf
from mirascene.physics.simulate import simulate_mjcf, simulate_urdf
from mirascene.physics.urdf import write_urdf

BOX = 0.4
"""The boxes' side (conftest.BOX; the fixture's ``box`` is checked against it)."""


def _export(folder, scene_dict, poses, floor):
    names = [f"object_{k:03d}" for k in range(len(poses))]
    sim = sim_scene(names, scene_dict["meshes"], poses, floor, export_preset("tiny"))
    return sim, write_mjcf(folder / "mjcf", sim), write_urdf(folder / "urdf", sim)


@pytest.fixture(scope="module")
def exported(settled, boxes_scene, tmp_path_factory):
    folder = tmp_path_factory.mktemp("after")
    return _export(folder, boxes_scene, [a.adjusted for a in settled.adjustments], settled.floor)


def test_the_files_load(exported, boxes_scene):
    assert boxes_scene["box"] == BOX
    _, xml, scene_json = exported
    m = mujoco.MjModel.from_xml_path(str(xml))
    assert m.nbody == 4 and m.njnt == 3  # the world and three free bodies
    client = pybullet.connect(pybullet.DIRECT)
    try:
        floor = pybullet.loadURDF(str(scene_json.parent / "floor.urdf"), physicsClientId=client)
        box = pybullet.loadURDF(str(scene_json.parent / "object_000.urdf"), physicsClientId=client)
        assert pybullet.getDynamicsInfo(floor, -1, physicsClientId=client)[0] == 0  # static
        mass = pybullet.getDynamicsInfo(box, -1, physicsClientId=client)[0]
        assert mass == pytest.approx(export_preset("tiny").density * BOX**3, rel=1e-6)
    finally:
        pybullet.disconnect(client)


def test_bodies_are_solid_boxes_on_the_floor(exported):
    """Mass ``rho s^3``, inertia ``m s^2 / 6 I`` about the centre; lowest point on ``z = 0``."""
    sim, _, _ = exported
    rho = export_preset("tiny").density
    for body in sim.bodies:
        m = rho * BOX**3
        assert body.mass == pytest.approx(m, rel=1e-6)
        assert np.allclose(body.inertia, m * BOX**2 / 6 * np.eye(3), rtol=1e-6, atol=1e-9)
        assert body.position[2] + body.visual.vertices[:, 2].min() == pytest.approx(0, abs=1e-3)
        assert len(body.parts) == 1  # a box is convex: its hull


@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_the_adjusted_scene_stays_still(exported, engine):
    _, xml, scene_json = exported
    drift = simulate_mjcf(xml, 2.0) if engine == "mujoco" else simulate_urdf(scene_json.parent)
    assert len(drift.translation) == 3 and drift.seconds == 2.0
    assert drift.max_translation < 0.01 and drift.max_rotation_deg < 2.0, drift


def test_the_fitted_scene_does_not(boxes_scene, settled, tmp_path):
    """The sunk box is pushed out of the floor: the test above is not vacuous."""
    _, xml, _ = _export(tmp_path, boxes_scene, boxes_scene["poses"], settled.floor)
    assert simulate_mjcf(xml, 2.0).max_translation > 0.01


def _l_shape() -> trimesh.Trimesh:
    """An L-shaped prism inside the canonical cube (not convex: 86 % of its hull)."""
    v = np.array([(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)], float) / 2.2 - 0.45
    f = np.array([(0, 1, 2), (0, 2, 3), (0, 3, 5), (3, 4, 5)])
    mesh = trimesh.creation.extrude_triangulation(v, f, 0.4)
    mesh.apply_translation((0, 0, -0.2))
    return mesh


def test_a_non_convex_object_is_decomposed(tmp_path):
    mesh = _l_shape()
    parts = convex_parts(mesh, export_preset("tiny"), float(mesh.volume))
    assert len(parts) >= 2
    for p in parts:
        assert p.is_watertight and p.volume == pytest.approx(p.convex_hull.volume, rel=1e-6)
    assert sum(p.volume for p in parts) == pytest.approx(mesh.volume, rel=0.05)
    assert sum(p.volume for p in parts) < 0.97 * mesh.convex_hull.volume  # tighter than the hull
