"""The protocol on whole scenes: identical scenes are perfect, known perturbations give known
values, a globally moved scene keeps its layout score, yawed objects are recovered, and broken
scenes become error rows."""

import numpy as np
import pytest
import trimesh

from mirascene.assets import AssetLibrary
from mirascene.config import data_preset
from mirascene.data.cases import find_cases, read_case
from mirascene.data.generate import generate
from mirascene.evaluate.metrics import sample_surface
from mirascene.evaluate.protocol import (
    EvaluationConfig,
    ObjectResult,
    SceneResult,
    evaluate_case,
    evaluate_correspondence,
    evaluate_scene,
    evaluation_frame,
    summarize,
)
from mirascene.export import SceneObject, write_scene_glb
from mirascene.geometry.transforms import rotation_z
from mirascene.render import render
from mirascene.render.environment import level_camera_pose
from mirascene.types import PinholeCamera, PosedObject, Sim3

FAST = EvaluationConfig(samples=2048, emd_samples=256)


@pytest.fixture(scope="module")
def case_dirs(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_scenes")
    library = AssetLibrary(sources=("procedural",))
    generate("scenes", out, 2, data_preset("tiny"), library, progress=False)
    return find_cases(out / "cases")


@pytest.fixture(scope="module")
def cases(case_dirs):
    return [read_case(c) for c in case_dirs]


def _l_shape() -> trimesh.Trimesh:
    """An asymmetric canonical object inside [-0.5, 0.5]^3."""
    sizes = [(0.9, 0.25, 0.25), (0.25, 0.5, 0.25), (0.2, 0.2, 0.5)]
    parts = [trimesh.creation.box(size) for size in sizes]
    parts[1].apply_translation((0.3, 0.35, 0.0))
    parts[2].apply_translation((-0.35, 0.0, 0.3))
    return trimesh.util.concatenate(parts)


@pytest.fixture(scope="module")
def own_scene():
    """An L-shape and a sphere on a Z-up world floor under a level camera (pitch 0.3)."""
    w2c = level_camera_pose(1.5, 0.3).matrix
    world = [
        Sim3(0.8, rotation_z(0.4), np.array([-0.5, 3.0, 0.5])),
        Sim3(0.6, np.eye(3), np.array([0.6, 3.5, 0.3])),
    ]
    meshes = [_l_shape(), trimesh.creation.icosphere(3, radius=0.5)]
    objects = [
        SceneObject(f"object_{k:03d}", m, Sim3.from_matrix(w2c @ p.matrix))
        for k, (m, p) in enumerate(zip(meshes, world))
    ]
    return objects, PinholeCamera.from_fov(np.deg2rad(60), 128, 128), np.linalg.inv(w2c)


def _moved(objects, c2w, world_motion, which=None):
    """``objects`` with ``world_motion (4, 4)`` applied in the world frame (to ``which``)."""
    m = np.linalg.inv(c2w) @ world_motion @ c2w
    return [
        SceneObject(o.name, o.mesh, Sim3.from_matrix(m @ o.pose.matrix, atol=1e-9))
        if which is None or k in which
        else o
        for k, o in enumerate(objects)
    ]


def _about(centre, rotation=None, scale=1.0, shift=(0, 0, 0)):
    m = np.eye(4)
    m[:3, :3] = scale * (np.eye(3) if rotation is None else rotation)
    m[:3, 3] = centre - m[:3, :3] @ centre + np.asarray(shift, float)
    return m


def _world_vertices(obj, c2w):
    return evaluation_frame(c2w).apply(obj.pose.apply(obj.mesh.vertices))


def test_identical_scenes_are_perfect(cases):
    for case in cases:
        r = evaluate_scene(case.objects, case.objects, case.camera, case.c2w, config=FAST)
        assert r.frame == "world" and len(r.objects) == case.num_objects
        for o in r.objects:
            assert o.cd == pytest.approx(0, abs=1e-20) and o.fscore == 1.0
            assert o.emd == pytest.approx(0, abs=1e-12) and o.add_s == 0.0
            assert o.iou_3d == pytest.approx(1.0, abs=1e-9)
            assert o.icp_rot == pytest.approx(0, abs=1e-6) and o.iou_2d == 1.0


def test_translation_gives_the_box_iou(cases):
    case = cases[0]
    delta = 0.1
    a = np.ptp(_world_vertices(case.objects[0], case.c2w)[:, 0])
    pred = _moved(case.objects, case.c2w, _about(np.zeros(3), shift=(delta, 0, 0)), which={0})
    cfg = EvaluationConfig(samples=2048, emd_samples=256, layout_alignment=False)
    r = evaluate_scene(pred, case.objects, case.camera, case.c2w, config=cfg)
    o = r.objects
    assert o[0].iou_3d == pytest.approx((a - delta) / (a + delta), abs=1e-9)
    assert all(x.iou_3d == pytest.approx(1.0) and x.add_s == 0 for x in o[1:])
    assert 0 < o[0].add_s and o[0].iou_2d < 1 and all(x.iou_2d == 1 for x in o[1:])
    assert o[0].cd == pytest.approx(0, abs=1e-20) and o[0].fscore == 1.0  # shape unchanged
    aligned = evaluate_scene(pred, case.objects, case.camera, case.c2w, config=FAST)
    assert aligned.objects[0].iou_3d == pytest.approx((a - delta) / (a + delta), abs=0.05)


def test_scaled_sphere_gives_known_values():
    """A sphere of radius r scaled to r' about its centre: ADD-S = (r' - r) / (2 r), the box IoU
    is (r / r')^3, and the silhouettes are nested discs of radii tan(asin(r / D))."""
    sphere = trimesh.creation.icosphere(4, radius=0.5)
    dist, s = 3.0, 1.1
    gt = [SceneObject("object_000", sphere, Sim3(1.0, np.eye(3), np.array([0, 0, -dist])))]
    pred = [SceneObject("object_000", sphere, Sim3(s, np.eye(3), np.array([0, 0, -dist])))]
    cam = PinholeCamera.from_fov(np.deg2rad(40), 256, 256)
    cfg = EvaluationConfig(samples=4096, emd_samples=256, layout_alignment=False)
    o = evaluate_scene(pred, gt, cam, config=cfg).objects[0]
    g = sample_surface(sphere.vertices, sphere.faces, 4096, np.random.default_rng([0, 0, 0]))
    radius = np.linalg.norm(g.points, axis=1)  # samples lie on flat faces, just inside r
    assert o.add_s == pytest.approx(2 * (s - 1) * radius.mean() / 2 / 1.0, rel=2e-3)
    assert o.iou_3d == pytest.approx(1 / s**3, abs=1e-12)
    disc = lambda r: r / np.sqrt(dist**2 - r**2)  # tan of the half-angle the sphere subtends
    assert o.iou_2d == pytest.approx((disc(0.5) / disc(0.5 * s)) ** 2, abs=0.01)
    assert o.cd == pytest.approx(0, abs=1e-20) and o.fscore == 1.0 and o.emd < 1e-9
    assert o.icp_rot < 0.05
    aligned = evaluate_scene(pred, gt, cam, config=FAST).objects[0]  # scene normalisation
    assert aligned.iou_3d == pytest.approx(1.0, abs=1e-3)


def test_known_rotation_gives_icp_rot(own_scene):
    objects, cam, c2w = own_scene
    frame = evaluation_frame(c2w)
    # ICP-Rot centres on the samples' mean: rotate about it (the documented seeds)
    mesh = objects[0].mesh
    g = sample_surface(mesh.vertices, mesh.faces, 2048, np.random.default_rng([0, 0, 0]))
    centre = frame.apply(objects[0].pose.apply(g.points)).mean(0)
    pred = _moved(objects, c2w, _about(centre, rotation_z(np.deg2rad(10))), which={0})
    r = evaluate_scene(pred, objects, cam, c2w, config=FAST)
    assert r.objects[0].icp_rot == pytest.approx(10.0, abs=1e-3)
    assert r.objects[1].icp_rot == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("yaw", [90, 180])
def test_yawed_object_is_recovered_by_the_sweep(own_scene, yaw):
    objects, cam, c2w = own_scene
    centre = _world_vertices(objects[0], c2w).mean(0)
    pred = _moved(objects, c2w, _about(centre, rotation_z(np.deg2rad(yaw))), which={0})
    o = evaluate_scene(pred, objects, cam, c2w, config=FAST).objects[0]
    assert o.cd < 1e-12 and o.fscore == 1.0 and o.emd < 1e-6 and o.alignment == "fine"
    cfg = EvaluationConfig(samples=2048, emd_samples=256, object_alignment=False)
    unaligned = evaluate_scene(pred, objects, cam, c2w, config=cfg).objects[0]
    assert unaligned.cd > 0.05 and unaligned.alignment == "none"


@pytest.mark.parametrize("yaw", [90, 25])
def test_globally_moved_scene_keeps_its_layout(cases, yaw):
    case = cases[1]
    motion = _about(np.zeros(3), rotation_z(np.deg2rad(yaw)), 1.3, (0.4, -0.3, 0.2))
    pred = _moved(case.objects, case.c2w, motion)
    r = evaluate_scene(pred, case.objects, case.camera, case.c2w, config=FAST)
    assert min(o.iou_3d for o in r.objects) > 0.99
    assert r.mean("add_s") > 0.05 and r.mean("iou_2d") < 0.5  # these see the motion
    if yaw == 90:  # a quarter turn commutes with the per-axis normalisation: shapes exact
        assert max(o.cd for o in r.objects) < 1e-12
    else:  # one pass: the turned scene's box, hence its scale, is off
        cfg = EvaluationConfig(samples=2048, emd_samples=256, renormalize=0, silhouettes=False)
        single = evaluate_scene(pred, case.objects, case.camera, case.c2w, config=cfg)
        assert single.mean("iou_3d") < 0.9


def test_object_count_mismatch_is_an_error_row(cases, case_dirs, tmp_path):
    case, case_dir = cases[0], case_dirs[0]
    with pytest.raises(ValueError, match="object count mismatch"):
        evaluate_scene(case.objects[:-1], case.objects, config=FAST)
    glb = tmp_path / "scene.glb"
    write_scene_glb(glb, [o.mesh for o in case.objects[:-1]], [o.pose for o in case.objects[:-1]])
    r = evaluate_case(case_dir, glb, config=FAST)
    assert r.error.startswith("object count mismatch") and r.objects == ()
    assert "missing prediction" in evaluate_case(case_dir, tmp_path / "none.glb").error


def test_samples_are_seeded_per_scene_and_object(cases):
    case = cases[0]
    pred = _moved(case.objects, case.c2w, _about(np.zeros(3), scale=1.02))
    cfg = EvaluationConfig(samples=512, emd_samples=64, silhouettes=False)
    a, b, c = (
        evaluate_scene(pred, case.objects, case.camera, case.c2w, index=i, config=cfg)
        for i in (3, 3, 4)
    )
    assert [o.add_s for o in a.objects] == [o.add_s for o in b.objects]
    assert [o.add_s for o in a.objects] != [o.add_s for o in c.objects]


def test_camera_frame_up_is_world_up(own_scene):
    _, _, c2w = own_scene
    scaled = c2w.copy()
    scaled[:3, :3] *= 2.0  # a Blender camera with scaled axes: the scale is stripped
    world = evaluation_frame(scaled)
    np.testing.assert_allclose(world.rotation, c2w[:3, :3], atol=1e-12)
    cam = evaluation_frame(c2w, "camera")
    np.testing.assert_allclose(c2w[:3, :3] @ cam.up, [0, 0, 1], atol=1e-12)
    assert evaluation_frame(None).name == "camera"


def test_summary_weighs_scenes_equally_and_round_trips():
    def obj(k, cd, icp=1.0):
        return ObjectResult(k, f"object_{k:03d}", cd, 1, 0, 1, icp, 1, 0)

    a = SceneResult("a", 0, (obj(0, 1.0, np.nan),))
    b = SceneResult("b", 1, (obj(0, 0.0), obj(1, 0.0), obj(2, 0.0)))
    bad = SceneResult("c", 2, error="object count mismatch: 1 predicted, 2 ground truth")
    s = summarize([a, b, bad])
    assert (s.scenes, s.errors, s.objects) == (2, 1, 4)
    assert s.means["cd"] == pytest.approx(0.5)  # not the object mean 0.25
    assert s.means["icp_rot"] == pytest.approx(1.0)  # the NaN scene is skipped
    back = SceneResult.from_dict(a.to_dict())
    assert back.name == "a" and np.isnan(back.objects[0].icp_rot)
    none_nan = {**a.to_dict(), "objects": [{**a.to_dict()["objects"][0], "icp_rot": None}]}
    assert np.isnan(SceneResult.from_dict(none_nan).objects[0].icp_rot)


def test_correspondence_settings(own_scene):
    objects, cam, _ = own_scene
    gt_render = render([PosedObject(o.mesh, o.pose) for o in objects], cam)
    same = evaluate_correspondence(objects, objects, cam, gt_render.ccm, gt_render.ccm_valid)
    for r in same:
        assert r.iou_2d == 1.0 and r.mesh_gt.chamfer == 0.0 and r.mesh_gt.f_scores == (1.0, 1.0)
        assert r.ccm_gt.chamfer < 1e-6 and r.ccm_gt.f_at(0.01) == 1.0  # float32 CCM
        assert r.ccm_mesh.chamfer < 1e-6
    shift = lambda p: Sim3(p.scale, p.rotation, p.translation + [0.05, 0, 0])
    moved = [SceneObject(o.name, o.mesh, shift(o.pose)) for o in objects]
    res = evaluate_correspondence(moved, objects, cam, gt_render.ccm, gt_render.ccm_valid)
    for r in res:
        assert r.mesh_gt.chamfer > 0.01 and r.iou_2d < 1 and r.ccm_gt.chamfer > 0.01
    assert evaluate_correspondence(objects, objects, cam)[0].ccm_gt is None
