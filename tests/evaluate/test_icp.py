"""Robust ICP: its building blocks on hand cases, ICP against Open3D's registration_icp, and the
yaw sweep recovering 90 / 180 degree turns that plain ICP cannot."""

import numpy as np
import pytest
import trimesh

from mirascene.evaluate.icp import (
    _dense_ranks,
    apply_rigid,
    estimate_normals,
    icp_point_to_plane,
    icp_point_to_point,
    trimmed_chamfer,
    trimmed_chamfer_scores,
    voxel_downsample,
)
from mirascene.evaluate.metrics import chamfer_distance, sample_surface
from mirascene.evaluate.robust_icp import (
    RobustIcpConfig,
    robust_icp,
)
from mirascene.geometry.transforms import axis_angle_to_matrix, rotation_angle, rotation_z


def _l_shape() -> trimesh.Trimesh:
    """An asymmetric object (no rotational symmetry about any axis)."""
    a = trimesh.creation.box((1.0, 0.3, 0.3))
    b = trimesh.creation.box((0.3, 0.6, 0.3))
    b.apply_translation((0.35, 0.45, 0.0))
    c = trimesh.creation.box((0.2, 0.2, 0.6))
    c.apply_translation((-0.4, 0.0, 0.3))
    return trimesh.util.concatenate([a, b, c])


def _samples(mesh, n, seed):
    return sample_surface(mesh.vertices, mesh.faces, n, np.random.default_rng(seed))


def _motion(deg, axis, t):
    m = np.eye(4)
    m[:3, :3] = axis_angle_to_matrix(
        np.deg2rad(deg) * np.asarray(axis, float) / np.linalg.norm(axis)
    )
    m[:3, 3] = t
    return m


def test_voxel_downsample_takes_cell_centroids():
    pts = np.array([[0.0, 0, 0], [0.1, 0, 0], [1.05, 0, 0], [1.15, 0.1, 0]])
    out = voxel_downsample(pts, 0.5)
    np.testing.assert_allclose(sorted(map(tuple, out)), [(0.05, 0, 0), (1.1, 0.05, 0)])


@pytest.mark.parametrize("cells", [50, 10**7])
def test_dense_ranks_are_numpys_unique(cells):
    """Counting (few cells) and the sort fallback (many) give ``np.unique``'s inverse and
    counts."""
    keys = np.random.default_rng(0).integers(0, cells, 1000)
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    got_inverse, got_counts = _dense_ranks(keys, cells)
    np.testing.assert_array_equal(got_inverse, inverse)
    np.testing.assert_array_equal(got_counts, counts)


def test_estimate_normals_of_a_plane():
    pts = np.random.default_rng(0).random((500, 3)) * [1, 1, 0]
    n = estimate_normals(pts, 20)
    np.testing.assert_allclose(np.abs(n[:, 2]), 1.0, atol=1e-9)


def test_trimmed_chamfer_ignores_a_few_outliers():
    pts = np.random.default_rng(1).random((100, 3))
    noisy = pts.copy()
    noisy[:5] += 10.0  # 5% outliers, below the 20% trim
    assert trimmed_chamfer(pts, pts) == 0.0
    assert trimmed_chamfer(noisy, pts) == pytest.approx(0.0, abs=1e-12)
    assert trimmed_chamfer(noisy, pts, trim=0.0) > 0.4


def test_trimmed_chamfer_scores_move_the_source():
    """One score per rigid motion, each that of the moved cloud (the reverse direction is
    queried through the inverse motion)."""
    rng = np.random.default_rng(2)
    a, b = rng.random((3000, 3)), rng.random((2500, 3)) + 0.1
    motions = [_motion(deg, [0, 0, 1], [0.1 * deg / 90, 0, 0]) for deg in (0, 45, 90, 180)]
    scores = trimmed_chamfer_scores(a, b, np.stack(motions), 0.2, 1000)
    direct = [trimmed_chamfer(apply_rigid(m, a), b, 0.2, 1000) for m in motions]
    np.testing.assert_allclose(scores, direct, rtol=1e-12)
    assert len(set(np.round(scores, 6))) == 4


def test_point_to_point_recovers_a_small_motion_exactly():
    s = _samples(_l_shape(), 3000, 0)
    m = _motion(6, [1, 2, 3], [0.03, -0.02, 0.01])
    src = (s.points - m[:3, 3]) @ m[:3, :3]  # the inverse motion, so that R src + t = dst
    res = icp_point_to_point(src, s.points, 0.2, iterations=60)
    np.testing.assert_allclose(res.matrix, m, atol=1e-8)
    assert res.fitness == 1.0 and res.inlier_rmse < 1e-8


def test_point_to_plane_converges_on_other_samples():
    mesh = _l_shape()
    dst, src0 = _samples(mesh, 6000, 1), _samples(mesh, 6000, 2)  # no common points
    m = _motion(4, [0, 1, 1], [0.02, 0.0, -0.02])
    src = (src0.points - m[:3, 3]) @ m[:3, :3]
    res = icp_point_to_plane(src, dst.points, dst.normals, 0.1, iterations=60, tukey=0.05)
    assert np.degrees(rotation_angle(res.rotation, m[:3, :3])) < 0.1
    np.testing.assert_allclose(res.translation, m[:3, 3], atol=2e-3)


@pytest.mark.parametrize("plane", [False, True])
def test_icp_matches_open3d(plane):
    o3d = pytest.importorskip("open3d")
    reg = o3d.pipelines.registration
    mesh = _l_shape()
    dst, src0 = _samples(mesh, 4000, 3), _samples(mesh, 4000, 4)
    init = _motion(5, [1, 0, 1], [0.03, 0.02, 0.0])
    src = src0.points
    ps = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    pd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(dst.points))
    if plane:
        pd.normals = o3d.utility.Vector3dVector(dst.normals)
        est = reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=0.05))
        ours = icp_point_to_plane(src, dst.points, dst.normals, 0.1, init, 30, tukey=0.05)
    else:
        est = reg.TransformationEstimationPointToPoint()
        ours = icp_point_to_point(src, dst.points, 0.1, init, 30)
    theirs = reg.registration_icp(
        ps, pd, 0.1, init, est, reg.ICPConvergenceCriteria(max_iteration=30)
    )
    t = np.asarray(theirs.transformation)
    # same correspondences, same update, composed the same way (Euler Z-Y-X): equal to rounding
    assert np.degrees(rotation_angle(ours.rotation, t[:3, :3])) < 1e-6
    np.testing.assert_allclose(ours.translation, t[:3, 3], atol=1e-9)
    assert ours.fitness == pytest.approx(theirs.fitness, abs=1e-9)
    assert ours.inlier_rmse == pytest.approx(theirs.inlier_rmse, rel=1e-6)


@pytest.mark.parametrize("yaw", [90.0, 180.0])
def test_yaw_sweep_recovers_quarter_and_half_turns(yaw):
    mesh = _l_shape()
    gt, pred = _samples(mesh, 4000, 5), _samples(mesh, 4000, 6)  # independent samples
    rot = rotation_z(np.deg2rad(yaw))
    src = pred.points @ rot.T + [0.2, -0.1, 0.05]
    plain = icp_point_to_point(src, gt.points, 0.1, iterations=80)
    assert np.degrees(rotation_angle(plain.rotation, rot.T)) > 45  # stuck without the sweep
    res = robust_icp(src, gt.points, up=[0, 0, 1], target_normals=gt.normals)
    assert res.stage == "fine"
    assert res.yaw_deg == pytest.approx(360.0 - yaw if yaw < 180 else 180.0)
    assert np.degrees(rotation_angle(res.transform.rotation, rot.T)) < 0.5
    assert chamfer_distance(res.transform.apply(src), gt.points) < 2 * chamfer_distance(
        pred.points, gt.points
    )


def test_robust_icp_about_another_up_axis_and_with_estimated_normals():
    mesh = _l_shape()
    gt = (
        _samples(mesh, 3000, 7).points @ axis_angle_to_matrix([np.pi / 2, 0, 0]).T
    )  # Z-up -> Y-down
    up = np.array([0.0, -1.0, 0.0])
    rot = axis_angle_to_matrix(up * np.deg2rad(180))
    res = robust_icp(gt @ rot.T, gt, up=up)
    np.testing.assert_allclose(res.transform.apply(gt @ rot.T), gt, atol=1e-6)


def test_robust_icp_is_scale_free():
    """Distances are relative to the joint box: scaling both inputs scales the translation."""
    mesh = _l_shape()
    gt = _samples(mesh, 2000, 8).points
    src = gt @ rotation_z(np.deg2rad(100)).T + 0.1
    a, b = robust_icp(src, gt), robust_icp(10 * src, 10 * gt)
    np.testing.assert_allclose(a.transform.rotation, b.transform.rotation, atol=1e-9)
    np.testing.assert_allclose(10 * a.transform.translation, b.transform.translation, atol=1e-7)


@pytest.mark.parametrize("yaw", [90.0, 225.0])
def test_yaw_seeds_turn_about_the_joint_box_centre(yaw):
    """A prediction that over-samples one arm of the L (a doubled part) and is turned by
    ``yaw`` about the target's box centre: the box centres correspond, the centroids do not.
    Seeds moved onto the target centroid start every yaw off by that offset and end a quarter
    turn wrong; seeds turning about the joint box centre (the release's) recover the planted
    rotation and put every point back where it belongs."""
    mesh = _l_shape()
    arm = trimesh.creation.box((0.3, 0.6, 0.3))
    arm.apply_translation((0.35, 0.45, 0.0))  # the L's second part
    gt = _samples(mesh, 4000, 1)
    dense = np.concatenate([_samples(mesh, 4000, 3).points, _samples(arm, 8000, 2).points])
    centre = (gt.points.min(0) + gt.points.max(0)) / 2
    rot = rotation_z(np.deg2rad(yaw))
    src = (dense - centre) @ rot.T + centre  # so that target = rot^T (src - centre) + centre
    errors = {}
    for pivot in ("box", "centroid"):
        cfg = RobustIcpConfig(yaw_pivot=pivot)
        res = robust_icp(src, gt.points, up=[0, 0, 1], target_normals=gt.normals, config=cfg)
        errors[pivot] = np.degrees(rotation_angle(res.transform.rotation, rot.T))
        if pivot == "box":
            np.testing.assert_allclose(res.transform.apply(src), dense, atol=5e-3)
    assert errors["box"] < 0.5
    assert errors["centroid"] > 45  # the shape does tell the two seedings apart
