"""Metrics on hand-computed cases and against independent references (closed forms, brute
force, scipy's assignment solver, POT)."""

from itertools import permutations

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist, pdist

from mirascene.evaluate.metrics import (
    aabb_iou,
    add_s,
    bounding_box,
    chamfer_distance,
    correspondence_score,
    diameter,
    earth_movers_distance,
    f_score,
    icp_rotation_error,
    mask_iou,
    nearest_distances,
    pose_error,
    psnr,
    sample_surface,
)
from mirascene.geometry.transforms import axis_angle_to_matrix, rotation_z
from mirascene.geometry.types import Sim3


def test_aabb_iou_hand_cases():
    unit = np.array([[0, 0, 0], [1, 1, 1]], float)
    shifted = unit + [0.5, 0, 0]  # overlap 0.5, union 1.5
    assert aabb_iou(unit, unit) == pytest.approx(1.0)
    assert aabb_iou(unit, shifted) == pytest.approx(1 / 3)
    assert aabb_iou(unit, unit + 2) == 0.0
    inner = np.array([[0, 0, 0], [0.5, 0.5, 0.5]])
    assert aabb_iou(unit, inner) == pytest.approx(0.125)
    batch = aabb_iou(np.stack([unit, unit]), np.stack([shifted, inner]))
    np.testing.assert_allclose(batch, [1 / 3, 0.125])


def test_bounding_box():
    pts = np.array([[0, 1, 2], [-1, 5, 0], [3, 0, 1]], float)
    np.testing.assert_array_equal(bounding_box(pts), [[-1, 0, 0], [3, 5, 2]])


def test_pose_error_hand_case():
    pts = np.array([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]])
    truth = Sim3(2.0, np.eye(3), np.zeros(3))
    est = Sim3(2.2, rotation_z(np.deg2rad(10)), np.array([0.1, 0, 0]))
    e = pose_error(est, truth, pts)
    assert e.rotation_deg == pytest.approx(10.0)
    assert e.scale_rel == pytest.approx(0.1)
    assert e.translation_rel == pytest.approx(0.1 / (2 * np.sqrt(3)))
    same = pose_error(truth, truth, pts)
    assert same.box_iou == pytest.approx(1.0) and same.rotation_deg == pytest.approx(0, abs=1e-6)


def _grid(n=5, h=0.1):
    g = np.arange(n) * h
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def _antipodal_sphere(n=200, seed=0):
    u = np.random.default_rng(seed).normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return np.concatenate([u, -u])


def test_translated_grid_gives_the_closed_forms():
    """A grid of spacing h moved by |delta| < h / 2: every nearest neighbour is the point's own
    counterpart at distance |delta| (the next one is h - |delta| away), and no assignment beats
    the identity (sum ||x + delta - x_s|| >= ||N delta||), so all metrics are known exactly."""
    gt = _grid()
    delta = np.array([0.03, 0.0, 0.0])
    pred = gt + delta
    d = 0.4 * np.sqrt(3)  # grid diagonal
    assert chamfer_distance(pred, gt) == pytest.approx(2 * 0.03**2)
    assert chamfer_distance(pred, gt, squared=False) == pytest.approx(0.03)
    assert f_score(pred, gt, 0.031) == pytest.approx(1.0)
    assert f_score(pred, gt, 0.029) == 0.0
    assert earth_movers_distance(pred, gt) == pytest.approx(0.03)
    assert diameter(gt) == pytest.approx(d)
    assert add_s(pred, gt) == pytest.approx(0.03 / d)


def test_identical_sets_are_perfect():
    pts = np.random.default_rng(1).normal(size=(300, 3))
    assert chamfer_distance(pts, pts) == 0.0
    assert f_score(pts, pts) == 1.0
    assert earth_movers_distance(pts, pts) == pytest.approx(0.0, abs=1e-12)
    assert add_s(pts, pts) == 0.0


def test_radial_scale_of_a_sphere_gives_add_s():
    """Points r u_i against r' u_j: |r' u_i - r u_j|^2 = r^2 + r'^2 - 2 r r' cos(theta_ij) is
    smallest for j = i, so every distance is r' - r and ADD-S = 2 (r' - r) / (2 * 2 r)."""
    u = _antipodal_sphere()
    assert diameter(u) == pytest.approx(2.0)
    assert add_s(1.1 * u, u) == pytest.approx(0.1 / 2)
    assert chamfer_distance(1.1 * u, u) == pytest.approx(2 * 0.01)


def test_f_score_partial_precision_and_recall():
    gt = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]])
    pred = np.array([[0.0, 0, 0], [1, 0.05, 0], [10, 0, 0]])  # 2 of 3 near; covers 2 of 4
    p, r = 2 / 3, 2 / 4
    assert f_score(pred, gt, 0.1) == pytest.approx(2 * p * r / (p + r))
    nd = nearest_distances(pred, gt)
    np.testing.assert_allclose(nd.forward, [0, 0.05, 7])
    np.testing.assert_allclose(nd.backward, [0, 0.05, np.hypot(1, 0.05), np.hypot(2, 0.05)])


def test_metrics_are_batched():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(2, 3, 40, 3)), rng.normal(size=(2, 3, 50, 3))
    cd = chamfer_distance(a, b)
    assert cd.shape == (2, 3)
    assert cd[1, 2] == pytest.approx(chamfer_distance(a[1, 2], b[1, 2]))
    e = earth_movers_distance(a[..., :30, :], b[..., :30, :])
    assert e.shape == (2, 3) and e[0, 1] == pytest.approx(
        earth_movers_distance(a[0, 1, :30], b[0, 1, :30])
    )
    assert diameter(a).shape == (2, 3)


def test_emd_is_the_optimal_assignment():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    cost = cdist(a, b)
    brute = min(cost[np.arange(7), list(p)].mean() for p in permutations(range(7)))
    assert earth_movers_distance(a, b) == pytest.approx(brute)
    a, b = rng.random((256, 3)), rng.random((256, 3))
    cost = cdist(a, b)
    rows, cols = linear_sum_assignment(cost)
    assert earth_movers_distance(a, b) == pytest.approx(cost[rows, cols].mean())
    with pytest.raises(ValueError, match="equal-size"):
        earth_movers_distance(a, b[:10])


def test_emd_matches_pot():
    ot = pytest.importorskip("ot")
    rng = np.random.default_rng(4)
    a, b = rng.random((300, 3)), rng.random((300, 3)) + 0.2
    w = np.full(300, 1 / 300)
    assert earth_movers_distance(a, b) == pytest.approx(ot.emd2(w, w, cdist(a, b)), rel=1e-9)


def test_diameter_against_all_pairs_and_flat_sets():
    pts = np.random.default_rng(5).normal(size=(500, 3))
    assert diameter(pts) == pytest.approx(pdist(pts).max())
    flat = np.random.default_rng(6).random((100, 3)) * [1, 1, 0]  # coplanar: Qhull fails
    assert diameter(flat) == pytest.approx(pdist(flat).max())
    assert diameter(np.array([[0.0, 0, 0], [1, 1, 1]])) == pytest.approx(np.sqrt(3))


def test_icp_rotation_error_recovers_known_rotations():
    rng = np.random.default_rng(7)
    gt = rng.random((3000, 3)) * [1.0, 0.6, 0.3]  # anisotropic box: rotation is observable
    same = icp_rotation_error(gt, gt)
    assert same.valid and same.degrees == pytest.approx(0.0, abs=1e-6)
    for axis in ([0, 0, 1], [1, 1, 0]):
        rot = axis_angle_to_matrix(np.deg2rad(8.0) * np.asarray(axis) / np.linalg.norm(axis))
        pred = (gt - gt.mean(0)) @ rot.T + [5, 0, 0]  # translation is removed by centring
        assert icp_rotation_error(pred, gt).degrees == pytest.approx(8.0, abs=1e-4)


def test_icp_rotation_error_is_nan_without_correspondences():
    shell = _antipodal_sphere(500)  # diameter 2: normalised radius 0.5
    core = np.random.default_rng(8).normal(size=(100, 3)) * 1e-3
    res = icp_rotation_error(core, shell)
    assert not res.valid and np.isnan(res.degrees)


def test_mask_iou_hand_cases():
    a = np.zeros((4, 4), bool)
    a[:2, :2] = True
    b = np.zeros((4, 4), bool)
    b[:2, 1:3] = True  # overlap 2, union 6
    assert mask_iou(a, a) == 1.0
    assert mask_iou(a, b) == pytest.approx(1 / 3)
    assert mask_iou(a, ~a) == 0.0
    assert mask_iou(np.zeros((4, 4), bool), np.zeros((4, 4), bool)) == 0.0
    np.testing.assert_allclose(mask_iou(np.stack([a, a]), np.stack([a, b])), [1, 1 / 3])


def test_psnr_hand_cases():
    img = np.full((8, 8, 3), 0.5)
    assert psnr(img, img + 0.1) == pytest.approx(20.0)  # MSE 0.01
    assert psnr(img, img) == np.inf
    assert psnr(img * 255, img * 255 + 25.5, max_value=255) == pytest.approx(20.0)
    other = img.copy()
    other[:4] += 0.5
    mask = np.zeros((8, 8), bool)
    mask[4:] = True
    assert psnr(img, other, mask=mask) == np.inf
    assert psnr(img, other) == pytest.approx(10 * np.log10(1 / 0.125))


def test_correspondence_score_hand_case():
    gt = _grid(4, 0.1)
    s = correspondence_score(gt + [0.02, 0, 0], gt, (0.01, 0.05))
    assert s.chamfer == pytest.approx(0.02)
    assert s.f_at(0.01) == 0.0 and s.f_at(0.05) == 1.0 and s.points == 64
    empty = correspondence_score(np.zeros((0, 3)), gt)
    assert np.isnan(empty.chamfer) and empty.f_scores == (0.0, 0.0)


def test_sample_surface_is_seeded_uniform_and_on_the_surface():
    import trimesh

    box = trimesh.creation.box((1.0, 2.0, 4.0))  # faces of areas 2, 4, 8 (each twice)
    s = sample_surface(box.vertices, box.faces, 20000, np.random.default_rng(0))
    again = sample_surface(box.vertices, box.faces, 20000, np.random.default_rng(0))
    np.testing.assert_array_equal(s.points, again.points)
    half = np.array([0.5, 1.0, 2.0])
    on_face = np.isclose(np.abs(s.points), half, atol=1e-12)
    assert on_face.any(1).all() and (np.abs(s.points) <= half + 1e-12).all()
    # area weighting: the z faces (area 2 each) hold 2 / 28 of the samples, x faces 8 / 28
    share = on_face.mean(0)
    np.testing.assert_allclose(share, [16 / 28, 8 / 28, 4 / 28], atol=0.01)
    # normals are the face normals: +-e_axis on the face the point lies on
    axis = on_face.argmax(1)
    np.testing.assert_allclose(np.abs(s.normals[np.arange(20000), axis]), 1.0)
