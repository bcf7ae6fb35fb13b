"""Rotations and similarity transforms, batched over leading dimensions.

Conventions: column vectors, ``p' = s R p + t``; quaternions are ``(w, x, y, z)`` with ``w >= 0``
after normalisation where a sign must be chosen. References: Shoemake, "Uniform random
rotations" (Graphics Gems III, 1992); Rodrigues' rotation formula.
"""

from __future__ import annotations

import numpy as np

Y_UP_FROM_Z_UP = np.array(
    [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, -1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
"""``(4, 4)`` rotation by -90 deg about +X: canonical Z-up ``(x, y, z)`` to glTF Y-up
``(x, z, -y)``; ``+Z -> +Y``, ``+Y -> -Z``, ``+X`` fixed."""
Z_UP_FROM_Y_UP = Y_UP_FROM_Z_UP.T.copy()
"""``(4, 4)`` inverse of :data:`Y_UP_FROM_Z_UP` (+90 deg about X): ``(x, y, z) -> (x, -z, y)``."""


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` as ``(w, x, y, z)`` to rotation matrices ``(..., 3, 3)``.

    ``R = I + 2 w [v]_x + 2 [v]_x^2`` with ``v = (x, y, z)``; the input is normalised first.
    """
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    r = np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return r.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quaternion(r: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` to unit quaternions ``(..., 4)`` with ``w >= 0``.

    Uses the largest of the four diagonal combinations for stability (Shepperd's method).
    """
    r = np.asarray(r, dtype=np.float64)
    m = r.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    cand = np.stack(
        [
            tr,
            m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
            m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2],
            m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1],
        ],
        axis=1,
    )
    k = np.argmax(cand, axis=1)
    q = np.empty((m.shape[0], 4))
    big = np.sqrt(np.maximum(1.0 + cand[np.arange(len(k)), k], 1e-300)) / 2  # |component k|
    f = 1.0 / (4.0 * big)
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s10, s02, s21 = m[:, 1, 0] + m[:, 0, 1], m[:, 0, 2] + m[:, 2, 0], m[:, 2, 1] + m[:, 1, 2]
    rows = {
        0: (big, d21 * f, d02 * f, d10 * f),
        1: (d21 * f, big, s10 * f, s02 * f),
        2: (d02 * f, s10 * f, big, s21 * f),
        3: (d10 * f, s02 * f, s21 * f, big),
    }
    for case, comps in rows.items():
        sel = k == case
        q[sel] = np.stack([c[sel] for c in comps], axis=1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(r.shape[:-2] + (4,))


def random_rotation(rng: np.random.Generator, size: int | tuple[int, ...] = ()) -> np.ndarray:
    """Rotations ``(*size, 3, 3)`` drawn uniformly from SO(3) (Haar measure): normalised
    Gaussian quaternions are uniform on the 3-sphere."""
    size = (size,) if isinstance(size, int) else tuple(size)
    return quaternion_to_matrix(rng.standard_normal(size + (4,)))


def axis_angle_to_matrix(axis_angle: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` (axis times angle in radians) to ``(..., 3, 3)``.

    Rodrigues: ``R = I + sin(a) K + (1 - cos(a)) K^2`` with ``K = [axis]_x``.
    """
    v = np.asarray(axis_angle, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1)
    axis = v / np.where(angle > 0, angle, 1.0)[..., None]
    k = skew(axis)
    a = angle[..., None, None]
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * (k @ k)


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]_x`` ``(..., 3, 3)`` with ``[v]_x w = v x w``."""
    v = np.asarray(v, dtype=np.float64)
    z = np.zeros(v.shape[:-1])
    x, y, w = np.moveaxis(v, -1, 0)
    return np.stack([z, -w, y, w, z, -x, -y, x, z], axis=-1).reshape(v.shape[:-1] + (3, 3))


def rotation_z(theta: np.ndarray | float) -> np.ndarray:
    """Rotations ``(..., 3, 3)`` by ``theta`` radians about +Z."""
    theta = np.asarray(theta, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    o, z = np.ones_like(theta), np.zeros_like(theta)
    return np.stack([c, -s, z, s, c, z, z, z, o], axis=-1).reshape(theta.shape + (3, 3))


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation ``(..., 3, 3)`` taking unit vector ``a`` to unit vector ``b``.

    Axis ``a x b``, angle ``atan2(|a x b|, a . b)``; for opposite vectors any perpendicular
    axis is used.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = np.broadcast_arrays(a, b)
    cross = np.cross(a, b)
    sin = np.linalg.norm(cross, axis=-1)
    cos = np.sum(a * b, axis=-1)
    angle = np.arctan2(sin, cos)
    axis = np.where(sin[..., None] > 1e-12, cross / np.maximum(sin, 1e-300)[..., None], 0.0)
    # Opposite (or identical) vectors: pick a perpendicular axis; harmless when angle is 0.
    helper = np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    perp = np.cross(a, helper)
    perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
    axis = np.where(sin[..., None] > 1e-12, axis, perp)
    return axis_angle_to_matrix(axis * angle[..., None])


def rotation_angle(r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Geodesic distance ``(...,)`` in radians between rotations: the angle of ``R1^T R2``,
    ``arccos((tr(R1^T R2) - 1) / 2)``, computed stably as ``2 atan2(||q_v||, |q_w|)``."""
    q = matrix_to_quaternion(np.swapaxes(r1, -1, -2) @ r2)
    return 2 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def project_to_rotation(m: np.ndarray) -> np.ndarray:
    """The nearest rotation ``(..., 3, 3)`` to ``m`` in Frobenius norm (SVD, det fixed to +1)."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, 2] *= d[..., None]
    return u @ vt


def apply_similarity(
    scale: np.ndarray | float, rotation: np.ndarray, translation: np.ndarray, points: np.ndarray
) -> np.ndarray:
    """``s R p + t`` for points ``(..., N, 3)`` and transforms with leading dims ``(...)``."""
    s = np.asarray(scale, dtype=np.float64)[..., None, None]
    return s * (points @ np.swapaxes(rotation, -1, -2)) + np.asarray(translation)[..., None, :]


__all__ = [
    "Y_UP_FROM_Z_UP",
    "Z_UP_FROM_Y_UP",
    "apply_similarity",
    "axis_angle_to_matrix",
    "matrix_to_quaternion",
    "project_to_rotation",
    "quaternion_to_matrix",
    "random_rotation",
    "rotation_angle",
    "rotation_between",
    "rotation_z",
    "skew",
]
