"""The protocol on whole scenes: identical scenes are perfect, known perturbations give known
values, a globally moved scene keeps its layout score, yawed objects are recovered, failed
objects are scored at the caps (never dropping their scene), and only unreadable input becomes
an error row."""

import json
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from mirascene.evaluate.metrics import sample_surface
from mirascene.evaluate.protocol import (
    HIGHER_IS_BETTER,
    METRICS,
    EvaluationConfig,
    ObjectResult,
    SceneResult,
    evaluate_case,
    evaluate_scene,
    evaluation_frame,
    summarize,
)
from mirascene.formats.glb import SceneObject, write_scene_glb
from mirascene.geometry.transforms import rotation_z
from mirascene.geometry.types import PinholeCamera, Sim3

FAST = EvaluationConfig(samples=2048, emd_samples=256)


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


def _perturbed(objects, c2w):
    """Every object scaled by 1.04 about the world origin and shifted: imperfect, all placed."""
    return _moved(objects, c2w, _about(np.zeros(3), rotation_z(0.05), 1.04, (0.03, -0.02, 0)))


def _better(metric, a, b) -> bool:
    return a > b if metric in HIGHER_IS_BETTER else a < b


def test_a_failed_object_gets_the_caps_and_lowers_its_scene(cases):
    case = cases[0]
    n = case.num_objects
    pred = _perturbed(case.objects, case.c2w)
    full = evaluate_scene(pred, case.objects, case.camera, case.c2w, config=FAST)
    failed = evaluate_scene(pred[1:], case.objects, case.camera, case.c2w, config=FAST)
    assert (full.placed, failed.placed, len(failed.objects)) == (n, n - 1, n)
    lost, worst = failed.objects[0], FAST.worst()
    assert not lost.placed and lost.status == "missing" and lost.alignment == "missing"
    assert {m: getattr(lost, m) for m in METRICS} == worst
    assert worst == {"cd": 2.0, "fscore": 0, "emd": 1.0, "iou_3d": 0, "icp_rot": 180.0,
                     "iou_2d": 0, "add_s": 1.0}  # fmt: skip
    for m in METRICS:
        assert _better(m, full.mean(m), failed.mean(m)), m  # strictly worse with a failure
        if m != "iou_3d":  # per-object metrics: the others do not change, the mean is exact
            kept = [getattr(o, m) for o in full.objects[1:]]
            assert [getattr(o, m) for o in failed.objects[1:]] == kept
            assert failed.mean(m) == pytest.approx((worst[m] + sum(kept)) / n, rel=1e-12)
    s = summarize([full, failed])
    assert (s.scenes, s.errors, s.objects, s.placed) == (2, 0, 2 * n, 2 * n - 1)
    for m in METRICS:
        assert s.means[m] == pytest.approx((full.mean(m) + failed.mean(m)) / 2, rel=1e-12)


def test_nothing_placed_is_a_scene_of_caps(cases):
    case = cases[0]
    r = evaluate_scene([], case.objects, case.camera, case.c2w, config=FAST)
    assert r.error is None and r.placed == 0 and r.layout is None
    assert r.means() == FAST.worst()


def test_placed_values_are_clipped_at_the_caps(own_scene):
    objects, cam, c2w = own_scene
    far = _moved(objects, c2w, _about(np.zeros(3), shift=(0, 0, 5.0)), which={1})
    cfg = EvaluationConfig(samples=2048, emd_samples=256, layout_alignment=False)
    raw = evaluate_scene(far, objects, cam, c2w, config=replace(cfg, clip_to_caps=False))
    clipped = evaluate_scene(far, objects, cam, c2w, config=cfg)
    r = 0.6 * 0.5  # the sphere's radius: each point misses by ~ 5 - r, the diameter is 2 r
    assert raw.objects[1].add_s == pytest.approx((5.0 - r) / (2 * r), rel=0.01)  # > the cap
    assert clipped.objects[1].add_s == cfg.cap_add_s and clipped.objects[1].placed
    assert clipped.objects[0] == raw.objects[0]  # a good object is below every cap


def test_shuffled_predictions_are_paired_by_id(cases):
    case = cases[1]
    order = np.random.default_rng(0).permutation(case.num_objects)
    shuffled = [case.objects[k] for k in order[::-1]]
    r = evaluate_scene(shuffled, case.objects, case.camera, case.c2w, config=FAST)
    assert r.placed == case.num_objects
    assert all(o.fscore == 1.0 and o.add_s == 0.0 and o.iou_2d == 1.0 for o in r.objects)
    stray = SceneObject("object_099", case.objects[0].mesh, case.objects[0].pose)
    with pytest.raises(ValueError, match=r"ids \[99\] are not in the ground truth"):
        evaluate_scene([stray], case.objects, config=FAST)


def test_cases_with_failed_objects_are_scored_and_bad_input_is_an_error_row(
    cases, case_dirs, tmp_path
):
    case, case_dir = cases[0], case_dirs[0]
    n, objs = case.num_objects, case.objects
    glb = tmp_path / "a" / "scene.glb"  # the last object left out, as a failed fit is
    write_scene_glb(glb, [o.mesh for o in objs[:-1]], [o.pose for o in objs[:-1]])
    r = evaluate_case(case_dir, glb, config=FAST)
    assert r.error is None and r.placed == n - 1 and r.objects[-1].status == "missing"
    assert r.objects[0].fscore == 1.0 and r.objects[-1].cd == FAST.cap_cd
    # every node there, object 1 marked failed in poses.json: it counts as failed
    glb = tmp_path / "b" / "scene.glb"
    write_scene_glb(glb, [o.mesh for o in objs], [o.pose for o in objs])
    poses = {f"object_{k:03d}": {"status": "failed" if k == 1 else "ok"} for k in range(n)}
    (glb.parent / "poses.json").write_text(json.dumps(poses))
    r = evaluate_case(case_dir, glb, config=FAST)
    assert r.placed == n - 1 and not r.objects[1].placed and r.objects[1].status == "failed"
    # no scene.glb, every object failed (reconstruct writes none then): all at the caps
    (tmp_path / "c").mkdir()
    fails = {f"object_{k:03d}": {"status": "insufficient"} for k in range(n)}
    (tmp_path / "c" / "poses.json").write_text(json.dumps(fails))
    r = evaluate_case(case_dir, tmp_path / "c" / "scene.glb", config=FAST)
    assert r.error is None and r.placed == 0 and r.means() == FAST.worst()
    # unreadable or absent input: error rows
    assert "missing prediction" in evaluate_case(case_dir, tmp_path / "none.glb").error
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "scene.glb").write_bytes(b"not a glb")
    assert "scene.glb" in evaluate_case(case_dir, tmp_path / "d" / "scene.glb").error
    (tmp_path / "c" / "poses.json").write_text("{")
    assert "poses.json: unreadable" in evaluate_case(case_dir, tmp_path / "c" / "x.glb").error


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
