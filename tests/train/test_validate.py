"""Training-time validation: the peers on hand-computed cases, the pipeline's pose recovery with
failed fits scoring 0, and the whole ``validate_cogen`` against independent recomputations."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import torch
from torch.utils.data import default_collate

from conftest import make_data
from mirascene.data.dataset import SampleDataset
from mirascene.geometry.config import AlignConfig
from mirascene.geometry.types import Sim3
from mirascene.geometry.voxels import voxel_centers
from mirascene.model.mot import CoGenModel
from mirascene.model.vae import SparseStructureVAE
from mirascene.train.validate import (
    UPRIGHT,
    box_iou,
    ccm_free_pose,
    ccm_free_pose_iou,
    ccm_l1,
    ccm_l1_best_yaw,
    ccm_l1_symmetric,
    fit_mean_shape,
    mean_shape_iou,
    score_ccm_poses,
    validate_cogen,
    validate_vae,
)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else np.logical_and(a, b).sum() / union


# --- C = 0 peer -------------------------------------------------------------------------------


def test_zero_ccm_l1_on_a_tiny_batch():
    target = torch.full((2, 3, 2, 2), 9.0)  # invalid pixels hold 9: they must not count
    valid = torch.zeros(2, 1, 2, 2, dtype=torch.bool)
    for b, (i, j), c in ((0, (0, 0), (0.1, -0.2, 0.3)), (0, (1, 1), (0.4, 0.0, -0.5))):
        target[b, :, i, j], valid[b, 0, i, j] = torch.tensor(c), True
    target[1, :, 0, 1], valid[1, 0, 0, 1] = torch.tensor((-0.6, 0.6, 0.0)), True
    # |.| sums 0.6 + 0.9 + 1.2 = 2.7 over 3 pixels x 3 channels
    zero = ccm_l1(torch.zeros_like(target), target, valid)
    assert zero == pytest.approx(2.7 / 9, abs=1e-6)
    assert ccm_l1(target + 0.05, target, valid) == pytest.approx(0.05, abs=1e-6)
    assert ccm_l1(target, target, torch.zeros_like(valid)) == 0.0


def test_ccm_l1_best_yaw_forgives_a_turn_about_up_only():
    """A CCM turned about +Z by a grid angle scores 0 (plain L1 does not); a tilt is not
    forgiven; each sample gets its own angle; ``C = 0`` and the identity's bound hold."""
    g = torch.Generator().manual_seed(0)
    target = torch.rand(3, 3, 5, 5, generator=g) - 0.5
    valid = torch.rand(3, 1, 5, 5, generator=g) > 0.3

    def turn(c, deg, axis=2):
        a = np.deg2rad(deg)
        r = torch.eye(3)
        i, j = [k for k in range(3) if k != axis]
        r[i, i], r[i, j], r[j, i], r[j, j] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
        return torch.einsum("ab,nbhw->nahw", r, c)

    turned = torch.cat([turn(target[:1], 90), turn(target[1:2], -135), target[2:]])
    assert ccm_l1(turned, target, valid) > 0.1
    assert ccm_l1_best_yaw(turned, target, valid) == pytest.approx(0.0, abs=1e-6)
    tilted = turn(target, 90, axis=0)
    assert ccm_l1_best_yaw(tilted, target, valid) > 0.05
    zeros = torch.zeros_like(target)
    assert ccm_l1_best_yaw(zeros, target, valid) == pytest.approx(ccm_l1(zeros, target, valid))
    noisy = target + 0.1 * torch.randn(target.shape, generator=g)
    assert ccm_l1_best_yaw(noisy, target, valid) <= ccm_l1(noisy, target, valid) + 1e-7
    assert ccm_l1_best_yaw(target, target, torch.zeros_like(valid)) == 0.0


def test_ccm_l1_symmetric_forgives_only_the_shapes_own_turns():
    """With the true shape a solid of revolution, a CCM turned by any angle scores 0; with a
    chair-like shape (a back on one side) a quarter turn is not forgiven and the score is the
    plain L1; ``allowed`` restricts the best yaw to its turns (a slow per-turn minimum)."""
    g = torch.Generator().manual_seed(1)
    target = torch.rand(2, 3, 6, 6, generator=g) - 0.5
    valid = torch.ones(2, 1, 6, 6, dtype=torch.bool)
    a = np.pi / 2
    r = torch.tensor([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]).float()
    turned = torch.einsum("ab,nbhw->nahw", r, target)
    c = voxel_centers(16)
    x, y, z = c[..., 0], c[..., 1], c[..., 2]
    cylinder = (x**2 + y**2 < 0.3**2) & (np.abs(z) < 0.4)
    seat = (np.abs(x) < 0.3) & (np.abs(y) < 0.3)
    chair = seat & ((np.abs(z) < 0.06) | ((y > 0.2) & (z > 0)))
    occ = torch.from_numpy(np.stack([cylinder, chair])[:, None]).float()
    one = [(turned[i : i + 1], target[i : i + 1], valid[:1], occ[i : i + 1]) for i in (0, 1)]
    per = [ccm_l1_symmetric(*args) for args in one]
    assert per[0] == pytest.approx(0.0, abs=1e-6)
    plain = ccm_l1(turned[1:], target[1:], valid[:1])
    assert plain > 0.1 and per[1] == pytest.approx(plain, rel=0.05)
    assert ccm_l1_symmetric(turned, target, valid, occ) == pytest.approx(np.mean(per), rel=1e-5)
    zeros = torch.zeros_like(target)
    zero_l1 = ccm_l1(zeros, target, valid)
    assert ccm_l1_symmetric(zeros, target, valid, occ) == pytest.approx(zero_l1)
    allowed = np.zeros((2, 8), bool)
    allowed[0, 6] = True  # sample 0 may turn by 270 deg (undoing the 90), sample 1 by 180
    allowed[1, 4] = True
    slow = []
    for b in range(2):
        errs = []
        for k in (0, 6 if b == 0 else 4):
            t = -2 * np.pi * k / 8
            rk = torch.tensor([[np.cos(t), np.sin(t), 0], [-np.sin(t), np.cos(t), 0], [0, 0, 1]])
            back = torch.einsum("ab,bhw->ahw", rk.float(), turned[b])
            errs.append((back - target[b]).abs().sum())
        slow.append(float(min(errs)))
    got = ccm_l1_best_yaw(turned, target, valid, angles=8, allowed=allowed)
    assert got == pytest.approx(sum(slow) / (3 * valid.sum().item()), abs=1e-6)
    assert slow[0] == pytest.approx(0.0, abs=1e-4) and slow[1] > 1.0


# --- mean shape -------------------------------------------------------------------------------


def test_mean_shape_level_on_a_planted_set():
    """v0 in all four samples, v1 in three, v2 and v3 in one each: levels 1, 3/4, 1/4 give mean
    IoUs 11/24, 3/4 and 9/16, so the best is 3/4 with {v0, v1}."""
    members = {0: (0, 1, 2, 3), 1: (0, 1, 2), 2: (3,), 3: (0,)}  # voxel -> samples holding it
    occ = torch.zeros(4, 1, 2, 2, 2)
    for v, samples in members.items():
        for b in samples:
            occ[b, 0].view(-1)[v] = 1
    shape = fit_mean_shape(occ)
    assert shape.level == pytest.approx(0.75)
    assert shape.train_iou == pytest.approx(0.75)
    assert shape.samples == 4
    assert shape.occupancy.view(-1).tolist() == [True, True] + [False] * 6
    assert mean_shape_iou(shape.occupancy, occ) == pytest.approx(0.75)


def test_mean_shape_matches_a_brute_force_search():
    rng = np.random.default_rng(0)
    base = rng.random((6, 6, 6)) < 0.4
    occ = np.stack([base ^ (rng.random(base.shape) < 0.2) for _ in range(10)])
    mean = occ.mean(0)
    best = max(
        (np.mean([_iou(mean >= lv, o) for o in occ]), lv) for lv in sorted(set(mean.ravel()) - {0})
    )  # ties: max takes the highest level, as fit_mean_shape does
    shape = fit_mean_shape(torch.from_numpy(occ))
    assert shape.train_iou == pytest.approx(best[0], abs=1e-12)
    assert shape.level == pytest.approx(best[1])
    np.testing.assert_array_equal(shape.occupancy.numpy(), mean >= best[1])


def test_mean_shape_errors():
    with pytest.raises(ValueError, match="every training occupancy is empty"):
        fit_mean_shape(torch.zeros(3, 1, 2, 2, 2))
    with pytest.raises(ValueError, match="mean shape is"):
        mean_shape_iou(torch.ones(2, 2, 2, dtype=torch.bool), torch.ones(1, 1, 4, 4, 4))


# --- CCM-free pose ----------------------------------------------------------------------------


def _box_surface(extents, n: int = 9) -> np.ndarray:
    """Points on the six faces of the centred box of ``extents`` (symmetric: mean 0)."""
    g = np.linspace(-0.5, 0.5, n)
    out = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        for side, u, v in itertools.product((-0.5, 0.5), g, g):
            p = np.zeros(3)
            p[axis], p[others[0]], p[others[1]] = side, u, v
            out.append(p * np.asarray(extents))
    return np.array(out)


def test_upright_rotation_maps_canonical_up_to_camera_up():
    np.testing.assert_allclose(UPRIGHT @ [0, 0, 1], [0, 1, 0])
    np.testing.assert_allclose(UPRIGHT @ [0, 1, 0], [0, 0, -1])
    np.testing.assert_allclose(UPRIGHT @ [1, 0, 0], [1, 0, 0])
    np.testing.assert_allclose(UPRIGHT.T @ UPRIGHT, np.eye(3), atol=1e-15)
    assert np.linalg.det(UPRIGHT) == pytest.approx(1.0)


def test_ccm_free_pose_of_a_planted_box():
    extents, s0, t0 = np.array([0.8, 0.4, 0.6]), 2.0, np.array([0.1, -0.2, -3.0])
    true = Sim3(s0, UPRIGHT, t0)
    pose = ccm_free_pose(true.apply(_box_surface(extents)))
    np.testing.assert_allclose(pose.translation, t0, atol=1e-12)
    np.testing.assert_allclose(pose.rotation, UPRIGHT, atol=1e-15)
    # camera box diagonal s0 ||e||, mapped onto the unit box's diagonal sqrt(3)
    assert pose.scale == pytest.approx(s0 * np.sqrt(0.64 + 0.16 + 0.36) / np.sqrt(3))
    cube = ccm_free_pose(true.apply(_box_surface([1.0, 1.0, 1.0])))
    assert cube.scale == pytest.approx(s0)
    full = np.ones((8, 8, 8))
    assert box_iou(full, true, cube) == pytest.approx(1.0)
    assert ccm_free_pose(np.zeros((0, 3))) is None
    assert ccm_free_pose(np.ones((5, 3))) is None  # zero extent


def test_ccm_free_pose_iou_uses_the_masked_surface_pixels_only():
    true = Sim3(1.5, UPRIGHT, np.array([0.0, 0.0, -4.0]))
    pts = true.apply(_box_surface([1.0, 1.0, 1.0], n=4))  # 96 points
    pcm = np.zeros((3, 12, 12))
    pcm[:, :8, :] = pts.T.reshape(3, 8, 12)
    mask = np.zeros((12, 12))
    mask[:8] = 1
    mask[10, 0] = 1  # in the mask but no surface (Z = 0): ignored
    pcm[:, 11, 11] = [50, 50, -50]  # a surface point outside the mask: ignored
    batch = {
        "crop_pcm": torch.from_numpy(pcm)[None].float(),
        "crop_mask": torch.from_numpy(mask)[None, None].float(),
        "occupancy": torch.ones(1, 1, 8, 8, 8),
        "scale": torch.tensor([1.5]),
        "rotation": torch.from_numpy(UPRIGHT)[None].float(),
        "translation": torch.tensor([[0.0, 0.0, -4.0]]),
    }
    expected = box_iou(np.ones((8, 8, 8)), true, ccm_free_pose(pts))
    assert ccm_free_pose_iou(batch) == pytest.approx(expected, abs=1e-5)
    assert expected == pytest.approx(1.0, abs=1e-5)


# --- pose recovery with the pipeline's filters; failed fits score 0 --------------------------


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    root = make_data(tmp_path_factory.mktemp("val") / "objects", count=4, seed=5)
    data = SampleDataset(root)
    return default_collate([data[i] for i in range(len(data))])


def test_true_ccm_recovers_the_pose_and_a_failed_fit_scores_zero(batch):
    good = score_ccm_poses(batch["ccm"], batch)
    assert not good.failed.any()
    np.testing.assert_allclose(good.ious, 1.0, atol=1e-3)
    ccm = batch["ccm"].clone()
    ccm[0] = 0.0  # every value near the origin: the pipeline's filter leaves no pair
    bad = score_ccm_poses(ccm, batch)
    assert bad.failed.tolist() == [True] + [False] * (len(ccm) - 1)
    assert bad.ious[0] == 0.0
    np.testing.assert_allclose(bad.ious[1:], good.ious[1:])
    # the true CCM under an inlier floor no fit reaches: status insufficient, so 0 although the
    # transform the fit returns is close to the true one
    none = score_ccm_poses(batch["ccm"], batch, align=AlignConfig(min_inliers=10**6))
    assert none.failed.all() and (none.ious == 0.0).all()


def test_validate_cogen_reports_peers_beside_the_model(batch, micro):
    torch.manual_seed(0)
    cfg = micro()
    model, vae = CoGenModel(cfg).eval(), SparseStructureVAE(cfg.vae).eval()
    occ = batch["occupancy"]
    shape = fit_mean_shape(occ)
    before = torch.get_rng_state()
    v = validate_cogen(model, vae, batch, 2, 0, mean_shape=shape.occupancy)
    assert torch.equal(torch.get_rng_state(), before)  # the global RNG is untouched
    valid = batch["ccm_valid"].expand_as(batch["ccm"]).numpy()
    assert v.zero_ccm_l1 == pytest.approx(np.abs(batch["ccm"].numpy()[valid]).mean(), rel=1e-5)
    o = occ[:, 0].numpy() > 0.5
    assert v.mean_shape_iou == pytest.approx(np.mean([_iou(shape.occupancy.numpy(), x) for x in o]))
    assert v.ccm_free_pose_iou == pytest.approx(ccm_free_pose_iou(batch))
    assert 0.0 <= v.failed_fits <= 1.0
    assert 0.0 <= v.pose_iou <= 1.0 - v.failed_fits + 1e-12  # failed fits add 0
    logged = v.as_dict()
    assert v.ccm_l1_best_yaw <= v.ccm_l1_symmetric + 1e-7 <= v.ccm_l1 + 2e-7
    for key in ("ccm_l1", "pose_iou", "failed_fits", "zero_ccm_l1", "ccm_free_pose_iou"):
        assert f"val/{key}" in logged
    plain = validate_cogen(model, vae, batch, 2, 0)  # callable as the loop calls it
    assert plain.mean_shape_iou is None and "val/mean_shape_iou" not in plain.as_dict()
    assert plain.ccm_l1 == v.ccm_l1 and plain.pose_iou == v.pose_iou
    r = validate_vae(vae, batch, mean_shape=shape.occupancy)
    assert r.mean_shape_iou == pytest.approx(v.mean_shape_iou)


def test_validate_cogen_fits_with_the_models_inlier_tolerance(batch, micro):
    """Without an ``align``, the poses are fitted with the model's ``layout.align_alpha``: the
    same numbers as passing that tolerance explicitly, on the same weights and seed."""
    torch.manual_seed(0)
    cfg = micro()
    wide = dataclasses.replace(cfg, layout=dataclasses.replace(cfg.layout, align_alpha=0.3))
    model, vae = CoGenModel(cfg).eval(), SparseStructureVAE(cfg.vae).eval()
    model_wide = CoGenModel(wide).eval()
    model_wide.load_state_dict(model.state_dict())
    own = validate_cogen(model_wide, vae, batch, 2, 0)
    told = validate_cogen(model, vae, batch, 2, 0, align=AlignConfig(alpha=0.3))
    assert own.pose_iou == told.pose_iou and own.failed_fits == told.failed_fits
    assert validate_cogen(model, vae, batch, 2, 0).pose_iou == (
        validate_cogen(model, vae, batch, 2, 0, align=AlignConfig()).pose_iou
    )
    with pytest.raises(ValueError, match="align_alpha"):
        dataclasses.replace(cfg.layout, align_alpha=0.0)
