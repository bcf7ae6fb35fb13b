"""Plane fits: the least-squares plane against a closed form (exact planes, the normal equations
of ``z = a x + b y + c``), the robust fit under planted outliers against the true plane."""

import numpy as np
import pytest

from mirascene.geometry.plane import fit_plane, least_squares_plane, plane_from_normal_point
from mirascene.geometry.transforms import random_rotation


def planted(rng, n_in: int, n_out: int, noise: float, normal, offset: float):
    """``n_in`` points on ``normal . x + offset = 0`` (Gaussian noise ``noise`` along the
    normal, spread over 4 x 4) and ``n_out`` uniform outliers in a 4-unit cube above it."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.cross(normal, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.1:
        u = np.cross(normal, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    ab = rng.uniform(-2, 2, (n_in, 2))
    on = -offset * normal + ab[:, :1] * u + ab[:, 1:] * v
    on += rng.normal(0, noise, (n_in, 1)) * normal
    out = -offset * normal + rng.uniform(-2, 2, (n_out, 3)) + 2.5 * normal
    return np.concatenate([on, out]), np.r_[np.ones(n_in, bool), np.zeros(n_out, bool)]


def angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(np.clip(abs(np.dot(a, b)), -1, 1))))


def test_least_squares_recovers_an_exact_plane():
    rng = np.random.default_rng(0)
    n = random_rotation(rng)[:, 2]
    pts, _ = planted(rng, 200, 0, 0.0, n, 1.7)
    fit = least_squares_plane(pts)
    assert fit.ok
    assert angle_deg(fit.normal, n) < 1e-6
    assert np.isclose(np.linalg.norm(fit.normal), 1.0)
    assert fit.offset >= 0 and np.isclose(fit.offset, 1.7)
    assert fit.rms < 1e-9 and fit.inliers.all()


def test_least_squares_matches_the_normal_equations():
    """For ``z = a x + b y + c`` with noise along ``z`` only, the total least-squares plane of
    points with tiny noise is close to the ordinary least-squares plane from the normal
    equations; exact agreement holds when the noise vanishes."""
    rng = np.random.default_rng(1)
    xy = rng.uniform(-1, 1, (500, 2))
    a, b, c = 0.3, -0.2, -2.0
    z = a * xy[:, 0] + b * xy[:, 1] + c + rng.normal(0, 1e-4, 500)
    pts = np.c_[xy, z]
    design = np.c_[xy, np.ones(500)]
    coef = np.linalg.solve(design.T @ design, design.T @ z)  # normal equations
    ref = np.array([coef[0], coef[1], -1.0])
    ref_offset = coef[2] / np.linalg.norm(ref)
    ref /= np.linalg.norm(ref)
    if ref_offset < 0:
        ref, ref_offset = -ref, -ref_offset
    fit = least_squares_plane(pts)
    assert angle_deg(fit.normal, ref) < 1e-3
    assert abs(fit.offset - ref_offset) < 1e-4
    # the TLS residual is minimal: no other plane from the normal equations does better
    tls = np.mean((pts @ fit.normal + fit.offset) ** 2)
    ols = np.mean((pts @ ref + ref_offset) ** 2)
    assert tls <= ols + 1e-15


def test_weights_select_the_points():
    rng = np.random.default_rng(2)
    p1, _ = planted(rng, 100, 0, 0.0, [0, 1, 0], 1.0)
    p2, _ = planted(rng, 100, 0, 0.0, [1, 0, 0], 3.0)
    w = np.r_[np.ones(100), np.zeros(100)]
    fit = least_squares_plane(np.r_[p1, p2], w)
    assert angle_deg(fit.normal, [0, 1, 0]) < 1e-6 and np.isclose(fit.offset, 1.0)
    assert fit.inliers[:100].all() and not fit.inliers[100:].any()


@pytest.mark.parametrize("outlier_share", [0.3, 0.6])
def test_robust_fit_ignores_planted_outliers(outlier_share):
    rng = np.random.default_rng(3)
    n_out = int(2000 * outlier_share)
    n = np.array([0.1, 0.95, -0.3])
    n /= np.linalg.norm(n)
    pts, truth = planted(rng, 2000 - n_out, n_out, 0.002, n, 1.2)
    fit = fit_plane(pts, 0.01, seed=0)
    assert fit.ok
    assert angle_deg(fit.normal, n) < 0.2
    assert abs(fit.offset - 1.2) < 2e-3
    assert fit.normal @ n > 0  # oriented towards the origin, as the true plane (offset > 0)
    tp = (fit.inliers & truth).sum() / truth.sum()
    fp = (fit.inliers & ~truth).sum() / (~truth).sum()
    assert tp > 0.99 and fp < 0.02
    # plain least squares over all points is pulled away by the outliers
    assert angle_deg(least_squares_plane(pts).normal, n) > 2.0


def test_robust_fit_is_deterministic_and_stops_early():
    rng = np.random.default_rng(4)
    pts, _ = planted(rng, 3000, 300, 0.001, [0, 1, 0], 0.8)
    a = fit_plane(pts, 0.01, seed=7)
    b = fit_plane(pts, 0.01, seed=7)
    assert np.array_equal(a.inliers, b.inliers) and np.array_equal(a.normal, b.normal)
    assert a.samples < 200  # 90% inliers: the bound asks for ~4 samples (one batch)


def test_non_finite_rows_are_never_inliers_and_orientation():
    rng = np.random.default_rng(5)
    pts, _ = planted(rng, 500, 0, 0.0, [0, -1, 0], -1.0)  # the plane y = -1 below the camera
    pts[::10] = np.nan
    fit = fit_plane(pts, 0.01)
    assert not fit.inliers[::10].any() and fit.inliers.sum() == 450
    assert np.allclose(fit.normal, [0, 1, 0]) and np.isclose(fit.offset, 1.0)
    assert fit.signed_distance(np.zeros(3)) > 0
    assert np.allclose(fit.signed_distance(fit.project(pts[1:5])), 0)


def test_failures_are_reported():
    assert fit_plane(np.zeros((2, 3)), 0.1).status == "insufficient"
    line = np.c_[np.linspace(0, 1, 50), np.zeros(50), np.zeros(50) - 1]
    assert least_squares_plane(line).status == "degenerate"
    assert fit_plane(line, 0.01).status in ("insufficient", "degenerate")
    with pytest.raises(ValueError, match="threshold"):
        fit_plane(np.zeros((5, 3)), 0.0)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        fit_plane(np.zeros((5, 2)), 0.1)


def test_plane_from_normal_point():
    p = plane_from_normal_point([0, 2, 0], [0, -1.5, -3])
    assert np.allclose(p.normal, [0, 1, 0]) and np.isclose(p.offset, 1.5)
    q = plane_from_normal_point([0, -1, 0], [0, -1.5, -3])
    assert np.allclose(q.normal, p.normal) and np.isclose(q.offset, p.offset)
