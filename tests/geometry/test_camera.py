"""Pinhole camera maths: intrinsics, unprojection, projection, pixel lookup."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mirascene.geometry.camera import (
    depth_from_pcm,
    depth_valid_mask,
    fov_from_intrinsics,
    intrinsics_from_fov,
    pixel_of_uv,
    project_points,
    unproject_depth,
)

fovs = st.floats(min_value=0.1, max_value=3.0)
sizes = st.integers(min_value=1, max_value=24)


@given(fov=fovs, width=sizes, height=sizes)
def test_intrinsics_fov_round_trip(fov, width, height):
    K = intrinsics_from_fov(fov, width, height)
    assert K.shape == (3, 3)
    np.testing.assert_allclose(fov_from_intrinsics(K, width), fov, rtol=1e-12)
    # the defining properties: the image half-width subtends half the fov, principal point centred
    np.testing.assert_allclose(np.arctan((width / 2) / K[0, 0]), fov / 2, rtol=1e-12)
    assert K[0, 0] == K[1, 1]
    assert (K[0, 2], K[1, 2]) == (width / 2, height / 2)
    np.testing.assert_array_equal(K[2], [0, 0, 1])
    assert K[0, 1] == K[1, 0] == 0


def test_intrinsics_broadcast_over_fov():
    fov = np.array([[0.5, 1.0, 1.5], [2.0, 2.5, 0.7]])
    K = intrinsics_from_fov(fov, 8, 6)
    assert K.shape == (2, 3, 3, 3)
    for idx in np.ndindex(fov.shape):
        np.testing.assert_array_equal(K[idx], intrinsics_from_fov(float(fov[idx]), 8, 6))
    np.testing.assert_allclose(fov_from_intrinsics(K, 8), fov, rtol=1e-12)


@pytest.mark.parametrize("fov", [0.0, -0.1, np.pi, np.nan])
def test_intrinsics_rejects_bad_fov(fov):
    with pytest.raises(ValueError, match="fov"):
        intrinsics_from_fov(fov, 4, 4)


def test_hand_computed_pixels():
    # W=4, H=2, fov 90 deg: fx = fy = (4/2) / tan(45 deg) = 2, cx = 2, cy = 1
    K = intrinsics_from_fov(np.pi / 2, 4, 2)
    np.testing.assert_allclose(K, [[2, 0, 2], [0, 2, 1], [0, 0, 1]], atol=1e-15)
    depth = np.array([[2.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0]])
    pcm = unproject_depth(depth, K)
    assert pcm.shape == (2, 4, 3)
    # pixel (0, 0): u = 0.5, v = 0.5, d = 2 -> X = (0.5-2)*2/2, Y = -(0.5-1)*2/2, Z = -2
    np.testing.assert_allclose(pcm[0, 0], [-1.5, 0.5, -2.0])
    # pixel (1, 3): u = 3.5, v = 1.5, d = 1 -> X = 1.5/2, Y = -0.5/2, Z = -1
    np.testing.assert_allclose(pcm[1, 3], [0.75, -0.25, -1.0])
    proj = project_points(pcm[1, 3][None], K)
    np.testing.assert_allclose(proj.uv, [[3.5, 1.5]])


@settings(max_examples=50, deadline=None)
@given(
    fov=fovs,
    width=sizes,
    height=sizes,
    seed=st.integers(0, 2**32 - 1),
    log_scale=st.floats(-3, 3),
)
def test_unproject_then_project_returns_pixel_centres(fov, width, height, seed, log_scale):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.1, 10.0, (height, width)) * 10.0**log_scale
    K = intrinsics_from_fov(fov, width, height)
    pcm = unproject_depth(depth, K)
    np.testing.assert_allclose(depth_from_pcm(pcm), depth, rtol=1e-12)
    proj = project_points(pcm.reshape(-1, 3), K)
    rows, cols = np.indices((height, width))
    centres = np.stack([cols + 0.5, rows + 0.5], axis=-1).reshape(-1, 2)
    np.testing.assert_allclose(proj.uv, centres, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(proj.depth, depth.ravel(), rtol=1e-12)
    assert proj.in_front.all()
    pix = pixel_of_uv(proj.uv, height, width)
    np.testing.assert_array_equal(pix.row, rows.ravel())
    np.testing.assert_array_equal(pix.col, cols.ravel())
    assert pix.inside.all()


def test_batched_unproject_matches_single():
    rng = np.random.default_rng(1)
    fov = np.array([0.6, 1.2, 2.0])
    K = intrinsics_from_fov(fov, 7, 5)
    depth = rng.uniform(1.0, 3.0, (3, 5, 7))
    pcm = unproject_depth(depth, K)
    assert pcm.shape == (3, 5, 7, 3)
    for b in range(3):
        np.testing.assert_array_equal(pcm[b], unproject_depth(depth[b], K[b]))
    proj = project_points(pcm.reshape(3, -1, 3), K)
    assert proj.uv.shape == (3, 35, 2)
    for b in range(3):
        np.testing.assert_allclose(proj.uv[b], project_points(pcm[b].reshape(-1, 3), K[b]).uv)


def test_invalid_depth_gives_nan_and_false_mask():
    depth = np.array([[1.0, np.nan, np.inf], [0.0, -2.0, 3.0]])
    expected_valid = np.array([[True, False, False], [False, False, True]])
    np.testing.assert_array_equal(depth_valid_mask(depth), expected_valid)
    pcm = unproject_depth(depth, intrinsics_from_fov(1.0, 3, 2))
    assert np.isnan(pcm[~expected_valid]).all()
    assert np.isfinite(pcm[expected_valid]).all()


def test_points_behind_camera_are_flagged():
    K = intrinsics_from_fov(1.0, 10, 10)
    pts = np.array([[0.1, 0.2, -1.0], [0.1, 0.2, 1.0], [0.0, 0.0, 0.0], [0.3, -0.1, -5.0]])
    proj = project_points(pts, K)
    np.testing.assert_array_equal(proj.in_front, [True, False, False, True])
    np.testing.assert_allclose(proj.depth, [1.0, -1.0, 0.0, 5.0])


def test_pixel_of_uv_outside_and_non_finite():
    uv = np.array([[-0.25, 1.0], [3.999, 1.5], [4.0, 0.0], [np.nan, 1.0], [1.0, 1e300]])
    pix = pixel_of_uv(uv, height=2, width=4)
    np.testing.assert_array_equal(pix.inside, [False, True, False, False, False])
    assert (pix.row[1], pix.col[1]) == (1, 3)
    assert (pix.row[3], pix.col[3]) == (-1, -1)
    assert pix.row[4] >= 2  # far below the image, still outside after clamping


def test_shape_errors():
    with pytest.raises(ValueError, match="3, 3"):
        unproject_depth(np.ones((2, 2)), np.eye(4))
    with pytest.raises(ValueError, match=r"\(\.\.\., N, 3\)"):
        project_points(np.ones((4, 2)), np.eye(3))
