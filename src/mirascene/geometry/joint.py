"""Joint shared-up alignment of several objects (paper, Appendix "Joint shared-up variant").

All objects rest on a common support, so their canonical +Z axes map to one camera-space
direction ``u``. Each rotation is ``R_k = R_u Rz(theta_k)`` with ``R_u e_z = u``. For a fixed
``u`` every object's ``theta_k``, ``s_k`` and ``t_k`` have a closed form: with ``q = R_u^T p``
and centred pairs ``(x_i, y_i)`` of ``(c_i, q_i)``,

    sum_i y_i . Rz(theta) x_i = a cos(theta) + b sin(theta) + h,
    a = H_xx + H_yy,  b = H_yx - H_xy,  h = H_zz,  H = sum_i y_i x_i^T,

so ``theta = atan2(b, a)``, ``g = sqrt(a^2 + b^2) + h``, ``s = g / sum |x_i|^2`` and the
least-squares cost is ``sum |y_i|^2 - g^2 / sum |x_i|^2``. Only the two degrees of freedom of
``u`` are searched (Nelder-Mead on the tangent plane), alternating with inlier re-selection at
each object's adaptive threshold, starting from the per-object RANSAC fits.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from mirascene.geometry.align import estimate_similarity, residuals, summarize_fit
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.points import column_mean, finite_rows
from mirascene.geometry.transforms import axis_angle_to_matrix, rotation_between, rotation_z
from mirascene.geometry.types import JointFit, Sim3, SimilarityFit

_EZ = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class UpConstrainedFit:
    """Closed-form per-object fit for a given up direction."""

    scale: float
    angle: float
    translation: np.ndarray
    cost: float
    """Least-squares cost divided by ``n delta^2`` (comparable across objects)."""


def fit_given_up(
    src: np.ndarray, dst: np.ndarray, up_rotation: np.ndarray, delta: float
) -> UpConstrainedFit:
    """Best ``(s, theta, t)`` with ``R = R_u Rz(theta)`` for pairs ``src, dst (N, 3)`` (module
    docstring); ``up_rotation`` is ``R_u (3, 3)``."""
    q = dst @ up_rotation  # rows q_i = R_u^T p_i
    mc, mq = column_mean(src), column_mean(q)
    x, y = src - mc, q - mq
    h = y.T @ x
    a, b = h[0, 0] + h[1, 1], h[1, 0] - h[0, 1]
    theta = float(np.arctan2(b, a))
    g = float(np.hypot(a, b) + h[2, 2])
    var = float((x * x).sum())
    yy = float((y * y).sum())
    scale = g / var if g > 0 and var > 0 else 1e-9
    cost = yy - max(g, 0.0) ** 2 / var if var > 0 else yy
    rot = up_rotation @ rotation_z(theta)
    t = column_mean(dst) - scale * rot @ mc
    return UpConstrainedFit(scale, theta, t, max(cost, 0.0) / (len(src) * delta**2))


def estimate_joint_similarity(
    sources: Sequence[np.ndarray],
    targets: Sequence[np.ndarray],
    *,
    initial: Sequence[SimilarityFit] | None = None,
    config: AlignConfig | None = None,
    rounds: int = 3,
    seed: int | None = None,
) -> JointFit:
    """Fit all objects of a scene with one shared up direction.

    Args:
        sources, targets: per object ``(N_k, 3)`` canonical and camera points.
        initial: per-object fits to start from; default: RANSAC on each object.
        config: alignment settings (threshold ``alpha``, ``n_min``, RANSAC).
        rounds: alternations of up-direction search and inlier re-selection (>= 1).

    Returns:
        A :class:`~mirascene.geometry.types.JointFit`. Objects whose independent fit failed keep it
        unchanged (their status says so, their angle is NaN and their rotation does not follow
        ``up``); with no good object the result is ``insufficient`` and carries the
        independent fits.

    Raises:
        ValueError: lists of different lengths, point arrays that are not ``(N, 3)`` alike, or
            ``rounds < 1``.
    """
    cfg = config or AlignConfig()
    if len(sources) != len(targets):
        raise ValueError(f"got {len(sources)} sources and {len(targets)} targets")
    if initial is not None and len(initial) != len(sources):
        raise ValueError(f"got {len(initial)} initial fits for {len(sources)} objects")
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    for k, (s, t) in enumerate(zip(sources, targets)):
        if np.shape(s) != np.shape(t) or np.ndim(s) != 2 or np.shape(s)[1] != 3:
            raise ValueError(
                f"object {k}: sources and targets must be (N, 3) alike, "
                f"got {np.shape(s)} and {np.shape(t)}"
            )
    if initial is None:
        initial = [
            estimate_similarity(s, t, "ransac", config=cfg, seed=seed)
            for s, t in zip(sources, targets)
        ]
    fits = list(initial)
    good = [k for k, f in enumerate(fits) if f.ok]
    if not good:
        angles = np.full(len(fits), np.nan)
        return JointFit(tuple(fits), _EZ.copy(), angles, float("inf"), "insufficient")
    pts = [(np.asarray(sources[k], float), np.asarray(targets[k], float)) for k in good]
    usable = [finite_rows(s) & finite_rows(t) for s, t in pts]
    pts = [(s[u], t[u]) for (s, t), u in zip(pts, usable)]
    deltas = [fits[k].threshold for k in good]
    inliers = [residuals(fits[k].transform, s, t) < d for k, (s, t), d in zip(good, pts, deltas)]

    up = _initial_up([fits[k] for k in good])
    objective = np.inf
    for _ in range(rounds):
        sets = [(s[i], t[i], d) for (s, t), i, d in zip(pts, inliers, deltas) if i.sum() >= 3]
        if not sets:
            break
        up, objective = _search_up(up, sets)
        r_up = rotation_between(_EZ, up)
        new = [_reselect(s, t, i, r_up, d) for (s, t), i, d in zip(pts, inliers, deltas)]
        if all(np.array_equal(a, b) for a, b in zip(new, inliers)):
            break
        inliers = new

    r_up = rotation_between(_EZ, up)
    angles = np.full(len(fits), np.nan)
    out = list(fits)
    for j, k in enumerate(good):
        s_all, t_all = np.asarray(sources[k], float), np.asarray(targets[k], float)
        s_in, t_in = pts[j][0][inliers[j]], pts[j][1][inliers[j]]
        if len(s_in) < 3:
            s_in, t_in = pts[j]
        f = fit_given_up(s_in, t_in, r_up, deltas[j])
        angles[k] = f.angle
        ok = finite_rows(s_all) & finite_rows(t_all)
        res = summarize_fit(
            _to_sim3(f, r_up),
            s_all,
            t_all,
            ok,
            deltas[j],
            fits[k].iterations,
            fits[k].refinements,
            "ok",
            "joint",
        )
        if int(res.inliers.sum()) < cfg.min_inliers:
            res = dataclasses.replace(res, status="insufficient")
        out[k] = res
    return JointFit(tuple(out), up, angles, float(objective), "ok")


def _reselect(src, dst, inliers, up_rotation, delta) -> np.ndarray:
    """Inliers of all pairs under the up-constrained fit of the current inliers."""
    if inliers.sum() < 3:
        return inliers
    f = fit_given_up(src[inliers], dst[inliers], up_rotation, delta)
    return residuals(_to_sim3(f, up_rotation), src, dst) < delta


def _to_sim3(f: UpConstrainedFit, up_rotation: np.ndarray) -> Sim3:
    return Sim3(f.scale, up_rotation @ rotation_z(f.angle), f.translation)


def _initial_up(fits: Sequence[SimilarityFit], cone_deg: float = 25.0) -> np.ndarray:
    """Robust consensus of the per-object up vectors ``R_k e_z``: the candidate with the most
    inlier-weighted support within ``cone_deg``, averaged with its supporters."""
    ups = np.stack([f.rotation[:, 2] for f in fits])
    wts = np.array([max(int(f.inliers.sum()), 1) for f in fits], float)
    close = ups @ ups.T > np.cos(np.deg2rad(cone_deg))
    best = int(np.argmax(close.astype(float) @ wts))
    mean = (wts[close[best]][:, None] * ups[close[best]]).sum(0)
    return mean / np.linalg.norm(mean)


def _search_up(up0: np.ndarray, sets) -> tuple[np.ndarray, float]:
    """Minimise the summed per-object cost over up directions near ``up0`` (2 parameters:
    a rotation vector in the tangent plane of ``up0``)."""
    base = rotation_between(_EZ, up0)

    def direction(v: np.ndarray) -> np.ndarray:
        return base @ axis_angle_to_matrix(np.array([v[0], v[1], 0.0])) @ _EZ

    def cost(v: np.ndarray) -> float:
        r_up = rotation_between(_EZ, direction(v))
        return sum(fit_given_up(s, t, r_up, d).cost for s, t, d in sets)

    res = minimize(
        cost,
        np.zeros(2),
        method="Nelder-Mead",
        options={
            "xatol": 1e-6,
            "fatol": 1e-9,
            "initial_simplex": np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.05]]),
        },
    )
    up = direction(res.x)
    return up / np.linalg.norm(up), float(res.fun)


__all__ = ["UpConstrainedFit", "estimate_joint_similarity", "fit_given_up"]
