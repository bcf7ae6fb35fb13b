"""Cameras and ground layouts: look-at against its definition, footprints that never overlap."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mirascene.data.layout import (
    compose,
    fitting_distance,
    group_sphere,
    look_at,
    orbit_eye,
    place_on_ground,
)
from mirascene.geometry.transforms import random_rotation
from mirascene.geometry.types import Sim3


@given(seed=st.integers(0, 2**32 - 1))
def test_look_at_puts_the_target_on_the_optical_axis(seed):
    rng = np.random.default_rng(seed)
    target = rng.normal(size=3)
    eye = orbit_eye(target, rng.uniform(0, 6.28), rng.uniform(-1.2, 1.2), rng.uniform(1, 9))
    w2c = look_at(eye, target)
    np.testing.assert_allclose(w2c.rotation @ w2c.rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(w2c.rotation) == pytest.approx(1.0)
    p = w2c.apply(target)
    np.testing.assert_allclose(p[:2], 0.0, atol=1e-9)  # on the axis ...
    assert p[2] == pytest.approx(-np.linalg.norm(eye - target))  # ... in front (-Z)
    np.testing.assert_allclose(w2c.apply(eye), 0.0, atol=1e-9)
    up = w2c.rotation @ np.array([0.0, 0.0, 1.0])
    assert up[1] > 0  # world up appears up in the image (+Y camera)
    assert abs(up[0]) < 1e-9  # and without roll


def test_look_at_rejects_a_vertical_view():
    with pytest.raises(ValueError, match="parallel"):
        look_at(np.array([0, 0, 5.0]), np.zeros(3))


def test_fitting_distance_hand_case():
    # a unit sphere in a 90 degree view: sin(45 deg) = r / d
    assert fitting_distance(1.0, np.pi / 2) == pytest.approx(np.sqrt(2))


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8))
def test_placements_never_overlap_and_rest_on_the_ground(seed, n):
    rng = np.random.default_rng(seed)
    bounds = [np.array([-rng.uniform(0.1, 0.5, 3), rng.uniform(0.1, 0.5, 3)]) for _ in range(n)]
    placed = place_on_ground(rng, bounds, (0.5, 2.0))
    for i, p in enumerate(placed):
        corners = np.array(np.meshgrid(*bounds[i].T, indexing="ij")).reshape(3, -1).T
        world = p.pose.apply(corners)
        assert world[:, 2].min() == pytest.approx(0.0, abs=1e-12)
        xy = world[:, :2] - p.translation[:2]
        assert np.linalg.norm(xy, axis=1).max() <= p.footprint + 1e-9
        size = p.scale * (bounds[i][1] - bounds[i][0]).max()
        assert 0.5 - 1e-9 <= size <= 2.0 + 1e-9
        for q in placed[:i]:
            assert (
                np.linalg.norm(p.translation[:2] - q.translation[:2]) >= p.footprint + q.footprint
            )


def test_group_sphere_holds_every_object():
    rng = np.random.default_rng(0)
    bounds = [np.array([[-0.3, -0.2, -0.5], [0.3, 0.2, 0.5]])] * 4
    placed = place_on_ground(rng, bounds, (1.0, 1.0))
    heights = [p.scale * 1.0 for p in placed]
    centre, radius = group_sphere(placed, heights)
    for p, b in zip(placed, bounds):
        corners = np.array(np.meshgrid(*b.T, indexing="ij")).reshape(3, -1).T
        assert np.linalg.norm(p.pose.apply(corners) - centre, axis=1).max() <= radius + 1e-9


def test_compose_matches_matrix_product():
    rng = np.random.default_rng(1)
    a = Sim3(1.0, random_rotation(rng), rng.normal(size=3))
    b = Sim3(2.5, random_rotation(rng), rng.normal(size=3))
    np.testing.assert_allclose(compose(a, b).matrix, a.matrix @ b.matrix, atol=1e-12)
