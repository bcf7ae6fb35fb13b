"""Layout streams: target encoding / decoding of CCM, Raw and Coord Cube, and their tokens."""

from __future__ import annotations

import dataclasses
from dataclasses import replace

import numpy as np
import pytest
import torch

from mirascene.data.dataset import coord_cube_target, raw_pose_target
from mirascene.geometry.transforms import random_rotation
from mirascene.geometry.types import Sim3
from mirascene.model import CCMLayout, CoGenModel, CoordCubeLayout, RawLayout
from mirascene.model.layouts import normalized_point_map


class _Posed:
    """Stands in for an ``ObjectSample``: the dataset's target functions read only ``pose``."""

    def __init__(self, pose: Sim3) -> None:
        self.pose = pose


def _poses(n: int, seed: int = 0) -> list[Sim3]:
    rng = np.random.default_rng(seed)
    rot = random_rotation(rng, n)
    return [Sim3(rng.uniform(0.5, 1.8), r, rng.normal(size=3) * [1, 1, 2] - [0, 0, 4]) for r in rot]


def _assert_same_pose(a: Sim3, b: Sim3, tol: float = 1e-5) -> None:
    assert abs(a.scale - b.scale) < tol
    np.testing.assert_allclose(a.rotation, b.rotation, atol=tol)
    np.testing.assert_allclose(a.translation, b.translation, atol=tol)


def test_ccm_target_and_decode(micro, batch):
    cfg = micro()
    stream = CCMLayout(cfg)
    b = batch(cfg, 2)
    x0 = stream.encode_target(b)
    valid = b["ccm_valid"].expand_as(x0)
    assert torch.all(x0[~valid] == 0)
    torch.testing.assert_close(x0[valid], 2.0 * b["ccm"][valid])  # [-0.5, 0.5] -> [-1, 1]
    torch.testing.assert_close(stream.decode(x0)[valid], b["ccm"][valid])
    assert float(stream.decode(torch.full_like(x0, 5.0)).max()) == 0.5
    assert torch.equal(stream.loss_mask(b), b["ccm_valid"].float())
    px = stream.pixels(b)
    assert px.shape == (2, 7, 32, 32) and float(px[:, :3].min()) >= -1.0
    torch.testing.assert_close(px[:, 4:], normalized_point_map(b["crop_pcm"], b["crop_mask"]))
    without = CCMLayout(dataclasses.replace(cfg, layout=replace(cfg.layout, ccm_point_map=False)))
    assert without.pixels(b).shape == (2, 4, 32, 32)
    torch.testing.assert_close(without.pixels(b), px[:, :4])
    del b["crop_pcm"]
    with pytest.raises(ValueError, match="crop_pcm"):
        stream.pixels(b)


def _slow_normalized(pcm: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Pixel by pixel: centroid and RMS radius of the masked valid points."""
    out = np.zeros_like(pcm)
    pts = [
        (i, j)
        for i in range(pcm.shape[1])
        for j in range(pcm.shape[2])
        if mask[0, i, j] and np.any(pcm[:, i, j] != 0)
    ]
    if not pts:
        return out
    p = np.array([pcm[:, i, j] for i, j in pts], np.float64)
    m = p.mean(0)
    rho = np.sqrt(np.mean(np.sum((p - m) ** 2, 1)))
    for (i, j), q in zip(pts, p):
        out[:, i, j] = (q - m) / (2 * rho)
    return out


def test_normalized_point_map_reference_and_invariance():
    g = torch.Generator().manual_seed(3)
    pcm = torch.randn(3, 3, 12, 12, generator=g) - torch.tensor([0.0, 0.0, 3.0])[:, None, None]
    mask = torch.rand(3, 1, 12, 12, generator=g) > 0.4
    pcm[0, :, :4] = 0.0  # invalid depth inside the mask does not count
    mask[2] = False  # an empty mask gives zeros
    got = normalized_point_map(pcm, mask)
    for k in range(3):
        want = _slow_normalized(pcm[k].numpy(), mask[k].numpy())
        np.testing.assert_allclose(got[k].numpy(), want, atol=1e-5)
    assert torch.all(got[2] == 0)
    # a similarity of the points: scale and translation drop out, the rotation carries through
    rot = torch.tensor(random_rotation(np.random.default_rng(0), 1)[0], dtype=torch.float32)
    moved = (
        torch.einsum("ij,bjhw->bihw", rot, pcm * 2.5)
        + torch.tensor([1.0, -2.0, 0.5])[:, None, None]
    )
    moved = torch.where((pcm != 0).any(1, keepdim=True), moved, 0.0)
    turned = torch.einsum("ij,bjhw->bihw", rot, got)
    torch.testing.assert_close(normalized_point_map(moved, mask)[:2], turned[:2], atol=1e-4, rtol=0)


def test_raw_target_round_trip(micro):
    stream = RawLayout(micro("raw"))
    poses = _poses(4)
    raw = torch.tensor(np.stack([raw_pose_target(_Posed(p)) for p in poses])).float()
    x0 = stream.encode_target({"raw_pose": raw})
    assert x0.shape == (4, 8)
    torch.testing.assert_close(x0[:, 0], raw[:, 0].log())  # log s
    torch.testing.assert_close(x0[:, 5:], raw[:, 5:] / stream.scene_scale)
    torch.testing.assert_close(stream.decode(x0), raw)
    # an unnormalised, sign-flipped quaternion decodes to the same rotation
    noisy = x0.clone()
    noisy[:, 1:5] *= -2.5
    for got, want in zip(stream.decode_pose(noisy), poses):
        _assert_same_pose(got, want)


def test_coord_cube_target_round_trip(micro):
    cfg = micro("coord_cube")
    stream = CoordCubeLayout(cfg)
    side = cfg.layout.coord_cube_resolution
    poses = _poses(3, seed=1)
    cube = np.stack([coord_cube_target(_Posed(p), side) for p in poses])
    x0 = stream.encode_target({"coord_cube": torch.tensor(cube).float()})
    assert x0.shape == (3, side**3, 3)
    torch.testing.assert_close(stream.decode(x0), torch.tensor(cube).float())
    for got, want in zip(stream.decode_pose(x0), poses):  # least-squares Sim(3) of the points
        _assert_same_pose(got, want, tol=1e-4)


def test_baselines_take_the_point_map(micro, batch):
    """Raw and Coord Cube see the crop's point map as extra layout condition tokens."""
    for layout in ("raw", "coord_cube"):
        torch.manual_seed(0)
        model = CoGenModel(micro(layout))
        b = batch(model.config, 1)
        with torch.no_grad():
            cond = model.encode_conditions(b)
            moved = model.encode_conditions(dict(b, crop_pcm=b["crop_pcm"] * 2))
        per_image = model.config.encoder.tokens_per_image
        assert torch.equal(cond.geometry, moved.geometry)
        assert torch.equal(cond.layout[:, : 4 * per_image], moved.layout[:, : 4 * per_image])
        assert not torch.equal(cond.layout[:, 4 * per_image :], moved.layout[:, 4 * per_image :])
    ccm = CoGenModel(micro("ccm"))
    assert ccm.point_map is None


def test_layout_token_grids(micro):
    cube = CoordCubeLayout(micro("coord_cube"))
    assert cube.num_tokens == 4**3 and cube.native_positions().shape == (64, 3)
    torch.testing.assert_close(cube.centres.min(), torch.tensor(-0.5 + 0.5 / 16))
    raw = RawLayout(micro("raw"))
    assert raw.num_tokens == 8 and raw.native_positions().shape == (8, 2)
    t = CoGenModel(micro("coord_cube")).transformer.token_positions()
    assert torch.all(t.layout[:, :2] >= 4) and torch.all(t.layout[:, 2] >= 0)
