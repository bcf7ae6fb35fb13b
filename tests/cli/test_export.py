"""``mira-scene export`` end to end: a generated case reconstructed with ``--oracle``, exported as
MJCF and URDF, loaded in MuJoCo and pybullet, where it stays still for 2 s; the bodies are the
reconstruction's objects at their adjusted poses (checked against ``poses.json`` by mapping the
exported visual meshes back to the camera frame). ``reconstruct --no-floor`` drops the floor
node of ``scene.glb`` and nothing else."""

import json

import mujoco
import numpy as np
import pybullet
import pytest
import trimesh

from mirascene.cli import main
from mirascene.formats.glb import FLOOR_NODE, read_scene_glb
from mirascene.physics.export import read_floor
from mirascene.physics.floor import floor_basis
from mirascene.physics.simulate import simulate_mjcf, simulate_urdf

FAST = ["--oracle", "--ccm-resolution", "64", "--occupancy-resolution", "32"]


@pytest.fixture(scope="module")
def reconstruction(source, tmp_path_factory):
    case_dir, _, _ = source
    out = tmp_path_factory.mktemp("export") / "rec"
    assert main(["reconstruct", str(case_dir), "--out", str(out), *FAST]) == 0
    return out


@pytest.fixture(scope="module")
def exported(reconstruction):
    dest = reconstruction.parent / "sim"
    args = ["export", str(reconstruction), "--mjcf", "--urdf", "--dest", str(dest)]
    assert main([*args, "--preset", "tiny"]) == 0
    return dest


def test_the_scene_has_a_floor(reconstruction):
    floor = read_floor(reconstruction)
    assert floor is not None and floor.ok
    (node,) = read_scene_glb(reconstruction / "scene.glb", names=[FLOOR_NODE])
    assert np.abs(floor.signed_distance(node.pose.apply(node.mesh.vertices))).max() < 1e-6


def test_the_files_load_and_stay_still(reconstruction, exported):
    poses = json.loads((reconstruction / "poses.json").read_text())
    placed = [k for k, p in poses.items() if p["status"] == "ok"]
    model = mujoco.MjModel.from_xml_path(str(exported / "mjcf" / "scene.xml"))
    assert model.njnt == len(placed)
    scene = json.loads((exported / "urdf" / "scene.json").read_text())
    assert len(scene["objects"]) == len(placed)
    client = pybullet.connect(pybullet.DIRECT)
    try:
        for f in [scene["floor"], *scene["objects"]]:
            assert pybullet.loadURDF(str(exported / "urdf" / f), physicsClientId=client) >= 0
    finally:
        pybullet.disconnect(client)
    for drift in (simulate_mjcf(exported / "mjcf" / "scene.xml"), simulate_urdf(exported / "urdf")):
        assert drift.max_translation < 0.01 and drift.max_rotation_deg < 2.0, drift


def test_the_bodies_are_the_adjusted_objects(reconstruction, exported):
    """The exported visual mesh of each object, taken back from the floor frame to the camera
    frame, is that object's canonical mesh at its adjusted ``poses.json`` pose."""
    poses = json.loads((reconstruction / "poses.json").read_text())
    objects = {o.name: o for o in read_scene_glb(reconstruction / "scene.glb")}
    floor = read_floor(reconstruction)
    b = floor_basis(np.asarray(floor.normal))
    model = mujoco.MjModel.from_xml_path(str(exported / "mjcf" / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for name, entry in poses.items():
        if entry["status"] != "ok":
            continue
        matrix = np.asarray(entry["physics"]["matrix"])
        want = trimesh.transformations.transform_points(objects[name].mesh.vertices, matrix)
        body = model.body(name).id
        path = exported / "mjcf" / "meshes" / f"{name}.obj"
        mesh = trimesh.load(path, force="mesh", process=False)
        world = mesh.vertices @ data.xmat[body].reshape(3, 3).T + data.xpos[body]
        back = world @ b.T  # floor frame -> camera frame, up to the frame's origin
        offset = (want - back).mean(axis=0)
        assert np.abs(want - back - offset).max() < 1e-6
        assert offset @ np.asarray(floor.normal) == pytest.approx(-floor.offset, abs=1e-6)


def test_no_floor_leaves_the_floor_node_out(source, reconstruction, tmp_path):
    case_dir, _, _ = source
    out = tmp_path / "nofloor"
    assert main(["reconstruct", str(case_dir), "--out", str(out), *FAST, "--no-floor"]) == 0
    with pytest.raises(ValueError, match=FLOOR_NODE):
        read_scene_glb(out / "scene.glb", names=[FLOOR_NODE])
    with_floor = read_scene_glb(reconstruction / "scene.glb")
    without = read_scene_glb(out / "scene.glb")
    assert [o.name for o in without] == [o.name for o in with_floor]
    assert read_floor(out) == read_floor(reconstruction)  # the floor is still recorded


def test_bad_calls_are_one_line_errors(reconstruction, tmp_path, capsys):
    assert main(["export", str(reconstruction)]) == 1
    assert "give --mjcf, --urdf or both" in capsys.readouterr().err
    assert main(["export", str(tmp_path), "--mjcf"]) == 1
    assert "scene.glb: no such file" in capsys.readouterr().err


def test_no_physics_exports_on_a_fallback_floor(source, tmp_path, capsys):
    """``--no-physics``: the poses as fitted, no floor recorded; ``export`` puts the scene on
    a floor under its lowest vertex (camera +Y up), where it loads and simulates."""
    case_dir, _, _ = source
    out = tmp_path / "raw"
    assert main(["reconstruct", str(case_dir), "--out", str(out), *FAST, "--no-physics"]) == 0
    poses = json.loads((out / "poses.json").read_text())
    assert read_floor(out) is None and not any("physics" in p for p in poses.values())
    assert main(["export", str(out), "--mjcf", "--preset", "tiny", "--check"]) == 0
    said = capsys.readouterr().out
    assert "a fallback floor" in said and "mujoco: largest drift" in said
    assert mujoco.MjModel.from_xml_path(str(out / "physics" / "mjcf" / "scene.xml")).njnt >= 1
