"""Rotations against SciPy's Rotation (a peer library) and closed forms."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from mirascene.geometry.transforms import (
    apply_similarity,
    axis_angle_to_matrix,
    matrix_to_quaternion,
    project_to_rotation,
    quaternion_to_matrix,
    random_rotation,
    rotation_angle,
    rotation_between,
    rotation_z,
)


@given(seed=st.integers(0, 2**32 - 1))
def test_quaternions_match_scipy(seed):
    rng = np.random.default_rng(seed)
    q = rng.standard_normal((16, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    ref = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()  # SciPy is (x, y, z, w)
    np.testing.assert_allclose(quaternion_to_matrix(q), ref, atol=1e-12)
    back = matrix_to_quaternion(ref)
    q_pos = q * np.sign(q[:, :1])
    np.testing.assert_allclose(back, q_pos, atol=1e-10)


def test_random_rotations_are_uniform_rotations():
    r = random_rotation(np.random.default_rng(0), 20000)
    np.testing.assert_allclose(
        r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    # Haar measure: E[R] = 0 and the angle has density (1 - cos a) / pi, mean pi/2 + 2/pi.
    np.testing.assert_allclose(r.mean(0), 0.0, atol=0.02)
    ang = rotation_angle(np.eye(3), r)
    assert abs(ang.mean() - (np.pi / 2 + 2 / np.pi)) < 0.02


@given(seed=st.integers(0, 2**32 - 1))
def test_axis_angle_and_angle_match_scipy(seed):
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((8, 3)) * rng.uniform(0, 3, (8, 1))
    np.testing.assert_allclose(
        axis_angle_to_matrix(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-12
    )
    a, b = random_rotation(rng, 8), random_rotation(rng, 8)
    ref = (Rotation.from_matrix(a).inv() * Rotation.from_matrix(b)).magnitude()
    np.testing.assert_allclose(rotation_angle(a, b), ref, atol=1e-9)


@given(seed=st.integers(0, 2**32 - 1))
def test_rotation_between_maps_a_to_b(seed):
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((6, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = rng.standard_normal((6, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[0], b[1] = -a[0], a[1]  # opposite and identical pairs
    r = rotation_between(a, b)
    np.testing.assert_allclose(np.einsum("kij,kj->ki", r, a), b, atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)


def test_rotation_z_and_projection():
    np.testing.assert_allclose(rotation_z(np.pi / 2) @ [1.0, 0, 0], [0, 1.0, 0], atol=1e-15)
    rng = np.random.default_rng(1)
    r = random_rotation(rng)
    noisy = r + 1e-3 * rng.standard_normal((3, 3))
    assert rotation_angle(project_to_rotation(noisy), r) < 5e-3
    np.testing.assert_allclose(project_to_rotation(r), r, atol=1e-12)


def test_apply_similarity_batched():
    rng = np.random.default_rng(2)
    r, s, t = random_rotation(rng, 3), rng.uniform(0.5, 2, 3), rng.standard_normal((3, 3))
    p = rng.standard_normal((3, 10, 3))
    out = apply_similarity(s, r, t, p)
    for k in range(3):
        np.testing.assert_allclose(out[k], s[k] * p[k] @ r[k].T + t[k], atol=1e-12)
