"""Valid correspondence extraction and the depth-edge filter."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from mirascene.geometry.camera import intrinsics_from_fov, unproject_depth
from mirascene.geometry.config import CorrespondenceConfig
from mirascene.geometry.correspondences import (
    depth_edge_score,
    extract_correspondences,
    extract_scene_correspondences,
)

CFG = CorrespondenceConfig()


def reference_edge_score(depth, valid, radius, dilation, eps=1e-6):
    """The obvious per-pixel loops, in float64."""
    h, w = depth.shape
    rho = np.full((h, w), -np.inf)
    for i in range(h):
        for j in range(w):
            if not valid[i, j]:
                continue
            win = (
                slice(max(0, i - radius), i + radius + 1),
                slice(max(0, j - radius), j + radius + 1),
            )
            vals = depth[win][valid[win]]
            rho[i, j] = (vals.max() - vals.min()) / (abs(vals.mean()) + eps)
    out = np.full((h, w), np.inf)
    for i in range(h):
        for j in range(w):
            if valid[i, j]:
                win = (
                    slice(max(0, i - dilation), i + dilation + 1),
                    slice(max(0, j - dilation), j + dilation + 1),
                )
                out[i, j] = rho[win].max()
    return out


def random_depth(rng, h, w, invalid_fraction=0.15):
    depth = rng.uniform(1.0, 1.2, (h, w)) * np.where(rng.random((h, w)) < 0.3, 2.0, 1.0)
    bad = rng.random((h, w)) < invalid_fraction
    depth[bad] = rng.choice([np.nan, np.inf, 0.0, -1.0], size=int(bad.sum()))
    return depth


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    h=st.integers(1, 23),
    w=st.integers(1, 23),
    radius=st.integers(0, 4),
    dilation=st.integers(0, 2),
)
def test_edge_score_matches_reference_loops(seed, h, w, radius, dilation):
    rng = np.random.default_rng(seed)
    depth = random_depth(rng, h, w)
    valid = np.isfinite(depth) & (depth > 0)
    fast = depth_edge_score(depth, radius=radius, dilation=dilation)
    ref = reference_edge_score(depth, valid, radius, dilation)
    assert fast.shape == (h, w)
    np.testing.assert_array_equal(np.isinf(fast), ~valid)
    np.testing.assert_allclose(fast[valid], ref[valid], rtol=1e-5, atol=1e-6)


def test_edge_score_strips_match_reference_on_tall_image():
    # taller than one strip of the fast path, so strip seams are exercised
    rng = np.random.default_rng(7)
    depth = random_depth(rng, 150, 9)
    valid = np.isfinite(depth) & (depth > 0)
    explicit = valid & (rng.random(depth.shape) < 0.9)
    fast = depth_edge_score(depth, valid=explicit, radius=3, dilation=1)
    ref = reference_edge_score(depth, explicit, 3, 1)
    np.testing.assert_array_equal(np.isinf(fast), ~explicit)
    np.testing.assert_allclose(fast[explicit], ref[explicit], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("dilation", [0, 1, 2])
def test_threshold_then_dilate_equivalence(dilation):
    rng = np.random.default_rng(dilation)
    depth = random_depth(rng, 90, 70)
    valid = np.isfinite(depth) & (depth > 0)
    rho = depth_edge_score(depth, radius=2, dilation=0)
    score = depth_edge_score(depth, radius=2, dilation=dilation)
    square = np.ones((2 * dilation + 1, 2 * dilation + 1), bool)
    for tau in [0.01, 0.05, 0.1, *np.quantile(rho[valid], [0.2, 0.5, 0.8])]:
        edges = ndimage.binary_dilation(valid & (rho > tau), structure=square)
        np.testing.assert_array_equal(score > tau, edges | ~valid)


def _scene(h=48, w=64, step_col=32, seed=0):
    """Two fronto-parallel planes at depth 2 (left) and 4 (right), a slight tilt on each."""
    rng = np.random.default_rng(seed)
    cols = np.arange(w)
    depth = np.where(cols < step_col, 2.0 + 0.001 * cols, 4.0 + 0.001 * cols)
    depth = np.broadcast_to(depth, (h, w)).copy()
    pcm = unproject_depth(depth, intrinsics_from_fov(1.0, w, h))
    ccm = rng.uniform(0.1, 0.5, (h, w, 3)) * rng.choice([-1, 1], (h, w, 3))
    return depth, pcm, ccm


def test_step_depth_discontinuity_removed_interiors_kept():
    h, w, c = 48, 64, 32
    _, pcm, ccm = _scene(h, w, c)
    mask = np.zeros((h, w), bool)
    mask[4:44, 6:60] = True
    res = extract_correspondences(ccm, pcm, mask)
    r, dil = CFG.edge_radius, CFG.edge_dilation
    # a window of radius r straddles the step iff c - r <= j <= c + r - 1 (rho >= 2/4 there,
    # while the tilt alone gives rho <= 2r * 0.001 / 2); dilation widens the band by dil
    band = (np.arange(w) >= c - r - dil) & (np.arange(w) <= c + r - 1 + dil)
    expected = mask & ~band[None, :]
    np.testing.assert_array_equal(res.pixels, np.argwhere(expected))
    assert res.candidates == mask.sum()
    assert res.edge_threshold == CFG.tau_edge
    np.testing.assert_array_equal(res.canonical, ccm[expected])
    np.testing.assert_array_equal(res.camera, pcm[expected])


def test_near_origin_and_invalid_pixels_excluded():
    rng = np.random.default_rng(5)
    h, w = 40, 50
    depth = np.full((h, w), 3.0)
    depth[rng.random((h, w)) < 0.1] = np.nan
    depth[rng.random((h, w)) < 0.05] = -1.0  # behind the camera
    pcm = unproject_depth(np.abs(depth), intrinsics_from_fov(1.2, w, h))
    pcm[depth < 0] *= [1, 1, -1]  # Z > 0: finite but invalid
    ccm = rng.uniform(-0.5, 0.5, (h, w, 3))
    ccm[rng.random((h, w)) < 0.3] *= 0.03  # many near-origin predictions
    ccm[rng.random((h, w)) < 0.05, 1] = np.inf
    mask = rng.random((h, w)) < 0.8
    ccm_valid = rng.random((h, w)) < 0.9
    edge_free = np.zeros((h, w))  # isolate Omega from the edge filter
    res = extract_correspondences(ccm, pcm, mask, ccm_valid=ccm_valid, edge_score=edge_free)
    with np.errstate(invalid="ignore"):
        omega = (
            mask
            & ccm_valid
            & np.isfinite(ccm).all(-1)
            & np.isfinite(pcm).all(-1)
            & (-pcm[..., 2] > 0)
            & (np.linalg.norm(ccm, axis=-1) > CFG.tau_origin)
        )
    np.testing.assert_array_equal(res.pixels, np.argwhere(omega))
    assert res.candidates == omega.sum() == len(res)
    # an explicit pcm_valid replaces the depth > 0 default (finiteness is always required)
    pcm_valid = rng.random((h, w)) < 0.5
    res2 = extract_correspondences(ccm, pcm, mask, ccm_valid, pcm_valid, edge_free)
    omega2 = mask & ccm_valid & pcm_valid & np.isfinite(pcm).all(-1) & np.isfinite(ccm).all(-1)
    with np.errstate(invalid="ignore"):
        omega2 &= np.linalg.norm(ccm, axis=-1) > CFG.tau_origin
    np.testing.assert_array_equal(res2.pixels, np.argwhere(omega2))


def test_edge_filter_disabled_on_noisy_depth():
    h, w = 40, 40
    depth, pcm, ccm = _scene(h, w)
    mask = np.zeros((h, w), bool)
    mask[5:35, 5:35] = True
    rng = np.random.default_rng(11)
    noisy = depth.copy()
    noisy[mask] = rng.uniform(1.0, 3.0, mask.sum())  # edges everywhere in the mask
    pcm = unproject_depth(noisy, intrinsics_from_fov(1.0, w, h))
    score = depth_edge_score(noisy, radius=CFG.edge_radius, dilation=CFG.edge_dilation)
    widest = CFG.tau_edge * max(CFG.edge_relax_factors)
    assert (score[mask] > widest).mean() > CFG.max_edge_removal  # every threshold removes too much
    res = extract_correspondences(ccm, pcm, mask)
    assert res.edge_threshold is None
    np.testing.assert_array_equal(res.pixels, np.argwhere(mask))


@pytest.mark.parametrize(
    ("edge_value", "expected_factor"),
    [(0.04, 1.0), (0.08, 2.0), (0.15, 4.0), (0.3, None)],
)
def test_edge_filter_relaxes_in_turn(edge_value, expected_factor):
    h, w = 30, 30
    _, pcm, ccm = _scene(h, w)
    mask = np.ones((h, w), bool)
    score = np.zeros((h, w))
    score[: int(0.8 * h)] = edge_value  # 80% of the pixels carry this score
    res = extract_correspondences(ccm, pcm, mask, edge_score=score)
    if expected_factor is None:
        assert res.edge_threshold is None
        assert len(res) == mask.sum()
    else:
        tau = CFG.tau_edge * expected_factor
        assert res.edge_threshold == pytest.approx(tau)
        np.testing.assert_array_equal(res.pixels, np.argwhere(mask & (score <= tau)))


def test_scene_equals_per_object():
    rng = np.random.default_rng(2)
    k, h, w = 5, 60, 70
    depth, _, _ = _scene(h, w, 35)
    for _ in range(4):  # a few boxes at other depths, overlapping
        r0, c0 = rng.integers(0, 40, 2)
        depth[r0 : r0 + 20, c0 : c0 + 25] = rng.uniform(1.0, 5.0)
    depth[rng.random((h, w)) < 0.05] = np.nan
    pcm = unproject_depth(depth, intrinsics_from_fov(0.9, w, h))
    ccms = rng.uniform(-0.5, 0.5, (k, h, w, 3)).astype(np.float32)
    ccms[rng.random((k, h, w)) < 0.05] = np.nan
    masks = np.zeros((k, h, w), bool)
    for i in range(k - 1):
        r0, c0 = rng.integers(0, 45, 2)
        masks[i, r0 : r0 + rng.integers(3, 20), c0 : c0 + rng.integers(3, 25)] = True
    # the last mask stays empty
    ccm_valid = rng.random((k, h, w)) < 0.95
    cfg = dataclasses.replace(CFG, edge_dilation=2)
    scene = extract_scene_correspondences(ccms, pcm, masks, ccm_valid=ccm_valid, config=cfg)
    assert len(scene) == k
    for i, got in enumerate(scene):
        one = extract_correspondences(ccms[i], pcm, masks[i], ccm_valid[i], config=cfg)
        np.testing.assert_array_equal(got.pixels, one.pixels)
        np.testing.assert_array_equal(got.canonical, one.canonical)
        np.testing.assert_array_equal(got.camera, one.camera)
        assert (got.candidates, got.edge_threshold) == (one.candidates, one.edge_threshold)
    assert len(scene[-1]) == 0 and scene[-1].pixels.shape == (0, 2)


def test_shape_mismatch_names_shapes():
    _, pcm, ccm = _scene(20, 30)
    with pytest.raises(ValueError, match=r"mask has shape \(20, 31\)"):
        extract_correspondences(ccm, pcm, np.ones((20, 31), bool))
    with pytest.raises(ValueError, match=r"pcm has shape \(20, 29, 3\)"):
        extract_correspondences(ccm, pcm[:, :29], np.ones((20, 30), bool))
    with pytest.raises(ValueError, match=r"masks has shape \(2, 20, 30\)"):
        extract_scene_correspondences(ccm[None], pcm, np.ones((2, 20, 30), bool))
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        depth_edge_score(np.ones((2, 3, 4)))
