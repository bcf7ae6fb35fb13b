"""The MoT transformer: stream (de)coupling, the shared positional basis, a stored forward."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from mirascene.model import CoGenModel
from mirascene.model.embeddings import (
    apply_rope,
    grid_positions,
    patchify,
    rope_axis_dims,
    rope_tables,
    sincos_embedding,
    unpatchify,
)


def _inputs(model, b, seed):
    g = torch.Generator().manual_seed(seed)
    xg = torch.randn(model.geometry_shape(b), generator=g)
    xl = torch.randn(model.layout_shape(b), generator=g)
    return xg, xl, torch.rand(b, generator=g)


def _model(micro, perturbed, **transformer):
    torch.manual_seed(0)
    return perturbed(CoGenModel(micro(**transformer)), seed=1).eval()


@pytest.mark.parametrize("pe", ["sincos", "rope"])
@pytest.mark.parametrize("joint", [False, True])
def test_stream_coupling(pe, joint, micro, batch, perturbed):
    model = _model(micro, perturbed, joint_attention=joint, position_embedding=pe)
    with torch.no_grad():
        cond = model.encode_conditions(batch(model.config, 2))
        xg, xl, t = _inputs(model, 2, seed=3)
        base = model(xg, xl, t, cond)
        new_layout = model(xg, xl + 1.0, t, cond)
        new_geometry = model(xg + 1.0, xl, t, cond)
    # the changed stream itself always moves
    assert not torch.equal(new_layout.layout, base.layout)
    assert not torch.equal(new_geometry.geometry, base.geometry)
    if joint:
        assert not torch.allclose(new_layout.geometry, base.geometry, atol=1e-4)
        assert not torch.allclose(new_geometry.layout, base.layout, atol=1e-4)
    else:  # fully decoupled: bit-identical
        assert torch.equal(new_layout.geometry, base.geometry)
        assert torch.equal(new_geometry.layout, base.layout)


def test_layout_condition_reaches_geometry_only_through_joint_attention(micro, batch, perturbed):
    for joint in (False, True):
        model = _model(micro, perturbed, joint_attention=joint)
        with torch.no_grad():
            cond = model.encode_conditions(batch(model.config, 1))
            xg, xl, t = _inputs(model, 1, seed=4)
            base = model(xg, xl, t, cond)
            other = dataclasses.replace(cond, layout=cond.layout + 1.0, pixels=-cond.pixels)
            moved = model(xg, xl, t, other)
        assert torch.equal(moved.geometry, base.geometry) != joint


@pytest.mark.parametrize("z_layout", [0.0, 3.5])
def test_layout_tokens_on_the_shared_plane(z_layout, micro):
    model = CoGenModel(micro(z_layout=z_layout))
    pos = model.transformer.token_positions()
    n = model.transformer.grid[0]  # 4 geometry tokens per side
    side = model.config.layout.ccm_resolution // model.config.layout.ccm_patch
    assert torch.equal(pos.geometry, grid_positions(n, n, n))
    assert torch.all(pos.layout[:, 2] == z_layout)  # on the plane z = z_layout
    rows, cols = pos.layout[:, 0] - n, pos.layout[:, 1] - n  # offset by (N, N)
    expected = grid_positions(side, side)
    assert torch.equal(torch.stack([rows, cols], 1), expected)
    # the absolute sin-cos embedding is of exactly these positions
    pe = sincos_embedding(pos.layout, model.config.transformer.width)
    assert torch.equal(model.transformer.layout_pe, pe)


def test_shared_pe_switch(micro):
    shared = CoGenModel(micro(position_embedding="rope")).transformer
    plain = CoGenModel(micro(position_embedding="rope", shared_pe=False)).transformer
    ng, _ = shared.num_tokens
    pos = shared.token_positions()
    cos, sin = rope_tables(
        torch.cat([pos.geometry, pos.layout]), shared.config.transformer.head_dim
    )
    assert torch.equal(shared.rope_cos, cos) and torch.equal(shared.rope_sin, sin)
    assert shared.layout_pe is None
    # w/o shared PE: layout tokens are not rotated and get a plain 2D sin-cos embedding instead
    assert torch.all(plain.rope_cos[ng:] == 1) and torch.all(plain.rope_sin[ng:] == 0)
    native = plain.layout.native_positions()
    assert native.shape[1] == 2
    assert torch.equal(plain.layout_pe, sincos_embedding(native, plain.config.transformer.width))
    absolute = CoGenModel(micro(shared_pe=False)).transformer
    assert torch.equal(absolute.layout_pe, plain.layout_pe)


def test_rope_is_relative():
    """Rotated dot products depend only on position differences."""
    g = torch.Generator().manual_seed(0)
    q, k = torch.randn(1, 1, 1, 24, generator=g), torch.randn(1, 1, 1, 24, generator=g)
    assert sum(rope_axis_dims(24)) == 24 and rope_axis_dims(64) == (22, 22, 20)

    def score(p, r):
        cq, sq = rope_tables(torch.tensor([p]), 24)
        ck, sk = rope_tables(torch.tensor([r]), 24)
        return (apply_rope(q, cq, sq) * apply_rope(k, ck, sk)).sum()

    a = score([1.0, 2.0, 3.0], [4.0, 0.0, 5.0])
    b = score([11.0, -3.0, 8.0], [14.0, -5.0, 10.0])
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("shape, patch", [((2, 3, 8, 8), 4), ((2, 5, 4, 4, 4), 2)])
def test_patchify_round_trip(shape, patch):
    x = torch.randn(shape)
    tokens = patchify(x, patch)
    grid = tuple(s // patch for s in shape[2:])
    assert tokens.shape == (2, int(torch.tensor(grid).prod()), shape[1] * patch ** len(grid))
    assert torch.equal(unpatchify(tokens, patch, grid), x)


# Produced once (torch 2.13.0 CPU, float32) by running the body of test_seeded_forward_slice --
# micro_config(), torch.manual_seed(0) before CoGenModel(...), perturb(seed=1), batch seed 5,
# inputs seed 6 -- and printing [round(v, 7) for v in out.geometry.flatten()[:6].tolist()]
# and the same for out.layout.flatten()[-6:]. A change here means the forward pass changed.
GEOMETRY_SLICE = [-0.0741293, 0.2017189, -0.0035145, 0.5190946, 0.0905383, 0.4685202]
LAYOUT_SLICE = [-0.6104795, 0.031473, -0.1402777, -0.2339035, -0.4290524, 0.7779006]


def test_seeded_forward_slice(micro, batch, perturbed):
    # the slices predate LayoutConfig.ccm_point_map: they pin the RGB-only CCM stream
    def rgb_only(**transformer):
        cfg = micro(**transformer)
        return dataclasses.replace(cfg, layout=dataclasses.replace(cfg.layout, ccm_point_map=False))

    model = _model(rgb_only, perturbed)
    with torch.no_grad():
        cond = model.encode_conditions(batch(model.config, 1, seed=5))
        out = model(*_inputs(model, 1, seed=6), cond)
    torch.testing.assert_close(
        out.geometry.flatten()[:6], torch.tensor(GEOMETRY_SLICE), atol=1e-5, rtol=0
    )
    torch.testing.assert_close(
        out.layout.flatten()[-6:], torch.tensor(LAYOUT_SLICE), atol=1e-5, rtol=0
    )


def test_gradient_checkpointing_gives_the_same_gradients(micro, batch, perturbed):
    model = _model(micro, perturbed)
    inputs = _inputs(model, 1, seed=7)
    grads = []
    for flag in (False, True):
        model.zero_grad()
        model.transformer.gradient_checkpointing = flag
        out = model(*inputs, model.encode_conditions(batch(model.config, 1)))
        (out.geometry.square().sum() + out.layout.square().sum()).backward()
        grads.append([p.grad.clone() for p in model.transformer.parameters()])
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-5)
