"""Procedural backgrounds and the ground-plane environment."""

from __future__ import annotations

import numpy as np
import pytest
from render_scenes import small_camera

from mirascene.assets.types import PosedObject
from mirascene.geometry.types import Sim3
from mirascene.render import Background, ground_plane, level_camera_pose, render

A, B = (0.1, 0.2, 0.3), (0.9, 0.7, 0.5)


def test_plain_and_gradient():
    img = Background.plain(A).image(5, 7)
    assert img.shape == (5, 7, 3) and img.dtype == np.float32
    np.testing.assert_allclose(img, np.broadcast_to(A, img.shape), rtol=1e-6)
    g = Background.gradient(A, B).image(10, 4)
    np.testing.assert_allclose(g[:, 0], g[:, 3])  # vertical only
    t = (np.arange(10) + 0.5) / 10
    np.testing.assert_allclose(g[:, 0], np.outer(1 - t, A) + np.outer(t, B), rtol=1e-6)


def test_noise_is_seeded_smooth_bounded_and_resolution_free():
    bg = Background.noise(seed=4, scale=0.2, colors=(A, B))
    img = bg.image(48, 64)
    np.testing.assert_array_equal(img, Background.noise(4, 0.2, (A, B)).image(48, 64))
    assert not np.array_equal(img, Background.noise(5, 0.2, (A, B)).image(48, 64))
    lo, hi = np.minimum(A, B), np.maximum(A, B)
    assert (img >= lo - 1e-6).all() and (img <= hi + 1e-6).all()
    assert np.ptp(img[..., 0]) > 0.3  # it varies ...
    assert np.abs(np.diff(img[..., 0], axis=1)).max() < 0.2  # ... smoothly
    # pixel j of an image W wide sits where pixel 3j + 1 of one 3W wide sits
    big = bg.image(3 * 48, 3 * 64)
    np.testing.assert_allclose(big[1::3, 1::3], img, atol=1e-6)
    # seeded colours without explicit ones
    np.testing.assert_array_equal(Background.noise(9).image(8, 8), Background.noise(9).image(8, 8))


def test_checker_and_random():
    c = Background.checker(A, B, scale=0.25).image(8, 8)
    np.testing.assert_allclose(c[0, 0], A, rtol=1e-6)
    np.testing.assert_allclose(c[0, 2], B, rtol=1e-6)
    np.testing.assert_allclose(c[2, 0], B, rtol=1e-6)
    np.testing.assert_allclose(c[2, 2], A, rtol=1e-6)
    kinds = set()
    for seed in range(20):
        bg = Background.random(np.random.default_rng(seed))
        again = Background.random(np.random.default_rng(seed))
        assert bg == again
        img = bg.image(16, 16)
        assert img.min() >= 0 and img.max() <= 1
        kinds.add(bg.kind)
    assert kinds == {"plain", "gradient", "noise", "checker"}


def test_invalid_backgrounds():
    with pytest.raises(ValueError):
        Background("plain", (A, B))
    with pytest.raises(ValueError):
        Background.plain((1.5, 0, 0))
    with pytest.raises(ValueError):
        Background("stripes", (A,))
    with pytest.raises(ValueError):
        Background.noise(0, scale=0.0)


def test_background_fills_only_the_misses():
    cam = small_camera()
    bg = Background.gradient(A, B)
    card = PosedObject(ground_plane(size=0.5), Sim3(1.0, np.eye(3), [0, 0, -2.0]))
    res = render([card], cam, background=bg)
    miss = res.instance == -1
    np.testing.assert_array_equal(res.rgb[miss], bg.image(96, 128)[miss])


def test_ground_plane_mesh():
    plane = ground_plane(height=0.3, size=4.0, color=(0.2, 0.4, 0.6), subdivisions=3)
    assert len(plane.faces) == 18
    np.testing.assert_allclose(plane.bounds, [[-2, -2, 0.3], [2, 2, 0.3]])
    np.testing.assert_allclose(plane.face_normals, np.tile([0, 0, 1.0], (18, 1)), atol=1e-12)
    np.testing.assert_allclose(plane.visual.vertex_colors[0, :3], [51, 102, 153])


def test_level_camera_sees_the_floor_at_the_analytic_depth():
    """Camera 1.5 above a Z-up floor, level: a pixel row v below the centre sees the floor at
    depth h fy / (v - cy)."""
    pose = level_camera_pose(1.5)
    np.testing.assert_allclose(pose.apply(np.array([0, 0, 1.5])), 0, atol=1e-12)
    np.testing.assert_allclose(pose.rotation @ [0, 0, 1], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(pose.rotation @ [0, 1, 0], [0, 0, -1], atol=1e-12)
    cam = small_camera()
    res = render([], cam, environment=[PosedObject(ground_plane(size=200.0), pose)])
    rows = np.arange(60, 96)
    expected = 1.5 * cam.intrinsics[1, 1] / (rows + 0.5 - cam.intrinsics[1, 2])
    np.testing.assert_allclose(res.depth[rows, 64], expected, rtol=1e-6)
    assert (res.depth[:48] == 0).all()  # nothing above the horizon
    np.testing.assert_allclose(res.normals[90, 10], [0, 1, 0], atol=1e-6)
    tilted = level_camera_pose(1.5, pitch=0.3)
    np.testing.assert_allclose(
        tilted.rotation.T @ [0, 0, -1], [0, np.cos(0.3), -np.sin(0.3)], atol=1e-12
    )
