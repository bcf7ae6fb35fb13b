"""``--protocol release``: each of the release's differences against a closed-form or
hand-computed case (pixel-corner rays on a square, isotropic vs per-axis normalisation on a box
of known extents, the sampled diameter of a box, the two alignment spaces, the unaligned
sample boxes of a translated cube), and the default protocol unchanged."""

import argparse

import numpy as np
import pytest
import trimesh

from mirascene.cli.evaluate import evaluation_config, register
from mirascene.evaluate import protocol
from mirascene.evaluate.alignment import _per_axis, posed_samples, silhouettes
from mirascene.evaluate.metrics import diameter, earth_movers_distance, mask_iou
from mirascene.evaluate.protocol import EvaluationConfig, evaluate_scene
from mirascene.evaluate.release import (
    corner_ray_camera,
    isotropic,
    release_emd,
    release_samples,
    release_seed,
    two_space_align,
)
from mirascene.evaluate.robust_icp import RobustIcpConfig, RobustIcpResult
from mirascene.evaluate.settings import PROTOCOLS, RELEASE
from mirascene.formats.glb import SceneObject
from mirascene.geometry.types import PinholeCamera, Sim3
from mirascene.render.environment import level_camera_pose

FAST = {"samples": 2048, "emd_samples": 256}
BOX = np.array([4.0, 2.0, 1.0])
"""Extents of the test box."""


def _corners(extents, centre=(0.0, 0.0, 0.0)) -> np.ndarray:
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    return signs * np.asarray(extents) / 2 + np.asarray(centre)


def _plate(x0, x1, y0, y1, z=-1.0) -> SceneObject:
    """A thin camera-facing box covering ``[x0, x1] x [y0, y1]`` at depth ``-z``."""
    mesh = trimesh.creation.box((x1 - x0, y1 - y0, 0.01))
    pose = Sim3(1.0, np.eye(3), np.array([(x0 + x1) / 2, (y0 + y1) / 2, z + 0.005]))
    return SceneObject("object_000", mesh, pose)


def _expected_mask(camera, x0, x1, y0, y1, corner: bool) -> np.ndarray:
    """Pixel (i, j) sees the plate at depth 1 iff its ray's point
    ``((u - cx) / fx, -(v - cy) / fy)`` lies inside, ``(u, v) = (j, i)`` at the corners and
    ``(j + 0.5, i + 0.5)`` at the centres."""
    k = camera.intrinsics
    off = 0.0 if corner else 0.5
    j = np.arange(camera.width) + off
    i = np.arange(camera.height)[:, None] + off
    x = (j - k[0, 2]) / k[0, 0]
    y = -(i - k[1, 2]) / k[1, 1]
    return (x0 < x) & (x < x1) & (y0 < y) & (y < y1)


def test_corner_rays_on_a_square_match_the_closed_form():
    camera = PinholeCamera(np.array([[8.0, 0, 4], [0, 8, 4], [0, 0, 1]]), 8, 8)
    # edges between ray positions: at depth 1 the corner rays sit at (j - 4) / 8 and the
    # centre rays at (j - 3.5) / 8; this square covers 3 corner columns, 2 centre columns
    box = (-0.01, 0.26, -0.01, 0.26)
    plate = _plate(*box)
    centre = silhouettes([plate], camera)[0]
    corner = silhouettes([plate], corner_ray_camera(camera))[0]
    np.testing.assert_array_equal(centre, _expected_mask(camera, *box, corner=False))
    np.testing.assert_array_equal(corner, _expected_mask(camera, *box, corner=True))
    assert centre.sum() == 4 and corner.sum() == 9  # 2 x 2 and 3 x 3 pixels


def test_corner_rays_change_the_2d_iou_of_a_scene_by_hand():
    """GT plate: 3 x 3 corner pixels / 2 x 2 centre pixels (above); the prediction shifted
    right by one corner column: corner masks overlap in 2 x 3 of 12 pixels (IoU 0.5), centre
    masks in 1 x 2 of 6 (IoU 1/3)."""
    camera = PinholeCamera(np.array([[8.0, 0, 4], [0, 8, 4], [0, 0, 1]]), 8, 8)
    gt = [_plate(-0.01, 0.26, -0.01, 0.26)]
    pred = [_plate(0.115, 0.385, -0.01, 0.26)]
    ours = evaluate_scene(pred, gt, camera, config=EvaluationConfig(**FAST))
    release = evaluate_scene(pred, gt, camera, config=EvaluationConfig(pixel_rays="corner", **FAST))
    assert ours.objects[0].iou_2d == pytest.approx(2 / 6)
    assert release.objects[0].iou_2d == pytest.approx(6 / 12)
    masks = [silhouettes(x, corner_ray_camera(camera)) for x in (pred, gt)]
    assert release.objects[0].iou_2d == pytest.approx(float(mask_iou(*masks)[0]))


def test_isotropic_normalisation_of_a_box_of_known_extents():
    pts = _corners(BOX, centre=(1.0, -2.0, 3.0))
    iso = isotropic(pts)
    np.testing.assert_allclose(iso.max(0), BOX / BOX.max())  # one factor: (1, 0.5, 0.25)
    np.testing.assert_allclose(iso.min(0), -BOX / BOX.max())
    per_axis, _ = _per_axis(pts)
    np.testing.assert_allclose(np.abs(per_axis), 0.95)  # every axis stretched to [-0.95, 0.95]


def test_release_emd_is_isotropic_where_ours_is_per_axis():
    """Corners of boxes (4, 2, 1) and (4, 1, 1): isotropically (+-1, +-0.5, +-0.25) and
    (+-1, +-0.25, +-0.25); every pairing moves y by >= 0.25, which the corner-to-corner
    pairing attains, so EMD = 0.25 (no pair is within the ICP's 0.1: it stays at identity).
    Per axis both are the same cube: EMD 0. A global similarity changes neither."""
    a = _corners(BOX)
    b = _corners((4.0, 1.0, 1.0))
    assert release_emd(a, b) == pytest.approx(0.25)
    moved = 3.0 * b + np.array([5.0, -1.0, 2.0])
    assert release_emd(a, moved) == pytest.approx(0.25)
    pa, pb = _per_axis(a)[0], _per_axis(b)[0]
    assert float(earth_movers_distance(pa, pb)) == pytest.approx(0.0, abs=1e-12)


def test_release_emd_aligns_by_plain_icp():
    """Box surface samples and the same points turned by 2 degrees about x, the box's longest
    axis (so that the isotropic scale is the same): the ICP takes the turn out exactly
    (EMD 0, the sets being equal); without it the identity pairing bounds EMD by the mean
    displacement ``2 sin(1 deg) r``, ``r`` the distance to the x axis."""
    obj = SceneObject("o", trimesh.creation.box(BOX), Sim3.identity())
    pts = release_samples(obj, 512, 7).points
    c, s = np.cos(np.radians(2)), np.sin(np.radians(2))
    turned = pts @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]]).T
    assert release_emd(pts, turned) == pytest.approx(0.0, abs=1e-9)
    raw = release_emd(pts, turned, icp=False)
    bound = 2 * np.sin(np.radians(1)) * np.linalg.norm(isotropic(pts)[:, 1:], axis=1).mean()
    assert 0 < raw <= bound + 1e-12


def test_release_sampler_streams_and_sampled_diameter_of_a_box():
    obj = SceneObject("o", trimesh.creation.box(BOX), Sim3(2.0, np.eye(3), np.ones(3)))
    seeds = {kind: release_seed(0, "scene", 3, kind) for kind in ("pred", "gt", "gt_diameter")}
    assert len(set(seeds.values())) == 3 and all(0 <= s < 2**32 for s in seeds.values())
    pred = release_samples(obj, 4096, seeds["pred"]).points
    again = release_samples(obj, 4096, seeds["pred"]).points
    gt = release_samples(obj, 4096, seeds["gt"]).points
    np.testing.assert_array_equal(pred, again)
    assert not np.allclose(pred, gt)  # prediction and GT: different streams
    np.testing.assert_array_equal(pred, pred.astype(np.float32))  # rounded to float32
    local = (pred - 1.0) / 2.0  # on the surface: some coordinate at +-extent / 2
    assert np.all(np.min(np.abs(np.abs(local) - BOX / 2), axis=1) < 1e-5)
    big = np.isclose(np.abs(local[:, 2]), BOX[2] / 2, atol=1e-5).mean()  # faces 4 x 2
    areas = np.array([BOX[0] * BOX[1], BOX[0] * BOX[2], BOX[1] * BOX[2]])
    assert big == pytest.approx(areas[0] / areas.sum(), abs=0.03)  # area-weighted
    exact = 2.0 * np.linalg.norm(BOX)  # the box's diagonal, posed at scale 2
    sampled = float(diameter(release_samples(obj, 4096, seeds["gt_diameter"]).points))
    assert 0.97 * exact < sampled <= exact + 1e-5


def _spy(log, score=lambda call: 1.0):
    def align(source, target, up, normals, icp):
        log.append({"source": source, "target": target, "normals": normals, "icp": icp})
        return RobustIcpResult(Sim3.identity(), 0.0, 1.0, score(len(log)), "fine")

    return align


def test_two_space_align_maps_back_and_compares_scaled_scores():
    """Source: a (4, 2, 1) box at c_s; target: the same box scaled by 3 at c_t. In the second
    space both are the box with longest side 2 at 0 (joint side e = 2): the voxel is halved,
    a score of 0.3 there is 0.6 against the first space's, and an identity there maps the
    source onto the target through x -> 3 (x - c_s) + c_t."""
    c_s, c_t = np.array([1.0, 2.0, 3.0]), np.array([-4.0, 0.0, 1.0])
    src, dst = _corners(BOX, c_s), _corners(3 * BOX, c_t)
    icp = RobustIcpConfig()
    log = []
    better = two_space_align(_spy(log, lambda n: 1.0 if n == 1 else 0.3))(src, dst, None, None, icp)
    assert log[1]["icp"].voxel == pytest.approx(icp.voxel / 2)
    np.testing.assert_allclose(log[1]["source"], log[1]["target"], atol=1e-12)
    assert better.score == pytest.approx(0.6)
    np.testing.assert_allclose(better.transform.apply(src), dst, atol=1e-12)
    log = []
    worse = two_space_align(_spy(log, lambda n: 0.5 if n == 1 else 0.3))(src, dst, None, None, icp)
    assert worse.score == 0.5 and worse.transform.scale == 1.0  # 0.6 > 0.5: the first


def _cubes_in_world(shift):
    """A side-0.8 cube axis-aligned in a Z-up world, and its copy moved by
    ``shift`` along world x, seen by a level camera."""
    w2c = level_camera_pose(1.5, 0.3).matrix
    mesh = trimesh.creation.box((0.8, 0.8, 0.8))
    world = [Sim3(1.0, np.eye(3), np.array([0.0, 3.0, 0.4]))]

    def posed(d):
        m = world[0].matrix.copy()
        m[0, 3] += d
        return [SceneObject("object_000", mesh, Sim3.from_matrix(w2c @ m, atol=1e-9))]

    return posed(shift), posed(0.0), np.linalg.inv(w2c)


def test_release_3d_iou_is_the_unaligned_sample_box_iou():
    """A cube of side L = 0.8 shifted by d = 0.2 along a world axis: the boxes overlap in
    (L - d) L^2, so IoU = (L - d) / (L + d) = 0.6 (every face holds samples, so the sample
    box is the cube's); ours aligns the layout first and scores ~1."""
    pred, gt, c2w = _cubes_in_world(0.2)
    release = EvaluationConfig(layout_alignment=False, box_points="samples", **FAST)
    r = evaluate_scene(pred, gt, None, c2w, config=release)
    assert r.objects[0].iou_3d == pytest.approx(0.6 / 1.0, abs=1e-5)
    ours = evaluate_scene(pred, gt, None, c2w, config=EvaluationConfig(**FAST))
    assert ours.objects[0].iou_3d > 0.99


def test_fine_normals_and_spaces_reach_the_object_icp():
    pred, gt, c2w = _cubes_in_world(0.1)
    for fields, normals, calls in (
        ({}, True, 1),
        ({"fine_normals": "estimated"}, False, 1),
        ({"icp_spaces": "both"}, True, 2),
    ):
        log = []
        cfg = EvaluationConfig(layout_alignment=False, **FAST, **fields)
        evaluate_scene(pred, gt, None, c2w, config=cfg, align=_spy(log))
        assert len(log) == calls
        assert all((e["normals"] is not None) == normals for e in log)


def test_release_preset_and_cli():
    release = EvaluationConfig.preset("release", samples=100, emd_samples=50)
    assert release.protocol == "release" and release.samples == 100
    assert all(getattr(release, f) == v for f, v in RELEASE.items())
    assert all(getattr(EvaluationConfig(), f) != v for f, v in RELEASE.items())
    assert EvaluationConfig().protocol == "ours" == EvaluationConfig.preset().protocol
    assert EvaluationConfig(emd="release").protocol == "custom"
    with pytest.raises(ValueError, match="protocol"):
        EvaluationConfig.preset("paper")
    with pytest.raises(ValueError, match="pixel_rays"):
        EvaluationConfig(pixel_rays="middle")
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers())
    base = ["evaluate", "--pred", "p", "--gt", "g", "--out", "o"]
    for name in PROTOCOLS:
        args = parser.parse_args([*base, "--protocol", name, "--renormalize", "0"])
        cfg = evaluation_config(args)
        assert cfg.protocol == name and cfg.renormalize == 0
    assert evaluation_config(parser.parse_args(base)) == EvaluationConfig()
    cfg = evaluation_config(parser.parse_args([*base, "--no-layout-alignment"]))
    assert cfg.layout_alignment is False and cfg.sampler == "shared"


def test_default_protocol_is_unchanged(own_scene, monkeypatch):
    """The default: one shared sample stream ``[seed, index, k]`` for prediction and GT, the
    exact vertex diameter, pixel-centre rays, and none of the release's code paths."""
    objects, camera, c2w = own_scene

    def forbidden(*args, **kwargs):
        raise AssertionError("the default protocol reached a release-only path")

    monkeypatch.setattr(protocol, "release_geometry", forbidden)
    monkeypatch.setattr(protocol, "corner_ray_camera", forbidden)
    seen = []

    def rotation_error(pred, gt, d):
        seen.append((pred, gt, d))
        return protocol.icp_rotation_error(pred, gt, d)

    cfg = EvaluationConfig(**FAST)
    r = evaluate_scene(
        objects, objects, camera, c2w, index=5, config=cfg, rotation_error=rotation_error
    )
    assert r.objects[0].cd == pytest.approx(0.0, abs=1e-12) and r.objects[0].iou_2d == 1.0
    for k, (pred, gt, d) in enumerate(seen):
        want = posed_samples(objects[k], cfg.samples, [cfg.seed, 5, k]).points
        np.testing.assert_array_equal(pred, want)
        np.testing.assert_array_equal(gt, want)
        assert d == float(diameter(protocol.posed_vertices(objects[k])))
