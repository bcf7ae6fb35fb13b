"""The training step's fast kernels compute the reference step: a seeded ``tiny`` model gives the
same flow loss and the same gradients with the MoT blocks' fused ops (``F.rms_norm``,
``addcmul`` residuals and modulation, pair-table RoPE over the joint sequence) as with the
blocks' original formulas, written out below as the reference."""

from __future__ import annotations

import dataclasses

import pytest
import torch
import torch.nn.functional as F

from mirascene.model import CoGenModel, tiny
from mirascene.model.embeddings import apply_rope, apply_rope_pairs, rope_pair_tables, rope_tables
from mirascene.model.flow import flow_loss
from mirascene.model.mot import MoTBlock


def _rms(norm, x):
    if isinstance(norm, torch.nn.Identity):
        return x
    return x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + 1e-6) * norm.gain


def _heads(x, heads):
    b, n, w = x.shape
    return x.view(b, n, heads, w // heads).transpose(1, 2)


def _merge(x):
    b, h, n, d = x.shape
    return x.transpose(1, 2).reshape(b, n, h * d)


def _modulate(x, shift, scale):
    return F.layer_norm(x, x.shape[-1:], eps=1e-6) * (1 + scale) + shift


def reference_block(self, xg, xl, temb, cond, rope=None):
    """``MoTBlock.forward`` as first written: per-stream RoPE by four products and a stack,
    RMS norm by hand, plain products and sums."""
    g, lay = self.geometry, self.layout
    mg = g.modulation(temb)[:, None].chunk(6, dim=-1)
    ml = lay.modulation(temb)[:, None].chunk(6, dim=-1)

    def qkv(e, h):
        q, k, v = (_heads(t, e.heads) for t in e.qkv(h).chunk(3, dim=-1))
        return _rms(e.q_norm, q), _rms(e.k_norm, k), v

    def cross(e, x, context):
        q = _rms(e.cross_q_norm, _heads(e.cross_q(e.cross_norm(x)), e.heads))
        k, v = (_heads(t, e.heads) for t in e.cross_kv(context).chunk(2, dim=-1))
        o = F.scaled_dot_product_attention(q, _rms(e.cross_k_norm, k), v)
        return e.cross_out(_merge(o))

    qg, kg, vg = qkv(g, _modulate(xg, mg[0], mg[1]))
    ql, kl, vl = qkv(lay, _modulate(xl, ml[0], ml[1]))
    ng = xg.shape[1]
    if rope is not None:  # the blocks get the pair tables; the reference rotates by (cos, sin)
        cos, sin = rope[0][:, 0::2], rope[1][:, 1::2]
        qg, kg = apply_rope(qg, cos[:ng], sin[:ng]), apply_rope(kg, cos[:ng], sin[:ng])
        ql, kl = apply_rope(ql, cos[ng:], sin[ng:]), apply_rope(kl, cos[ng:], sin[ng:])
    if self.joint:
        o = F.scaled_dot_product_attention(
            torch.cat([qg, ql], 2), torch.cat([kg, kl], 2), torch.cat([vg, vl], 2)
        )
        og, ol = o[:, :, :ng], o[:, :, ng:]
    else:
        og = F.scaled_dot_product_attention(qg, kg, vg)
        ol = F.scaled_dot_product_attention(ql, kl, vl)
    xg = xg + mg[2] * g.out(_merge(og))
    xl = xl + ml[2] * lay.out(_merge(ol))
    xg = xg + cross(g, xg, cond.geometry)
    xl = xl + cross(lay, xl, cond.layout)
    xg = xg + mg[5] * g.mlp(_modulate(xg, mg[3], mg[4]))
    xl = xl + ml[5] * lay.mlp(_modulate(xl, ml[3], ml[4]))
    return xg, xl


def _loss_and_grads(model, batch, latent):
    model.zero_grad(set_to_none=True)
    loss = flow_loss(model, batch, latent, model.config.flow, torch.Generator().manual_seed(7))
    loss.total.backward()
    grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
    return loss.total.detach(), grads


@pytest.mark.parametrize(
    "transformer", [{}, {"position_embedding": "rope"}, {"joint_attention": False}]
)
def test_fast_blocks_give_the_reference_loss_and_gradients(monkeypatch, batch, transformer):
    cfg = tiny("ccm")
    cfg = dataclasses.replace(cfg, transformer=dataclasses.replace(cfg.transformer, **transformer))
    torch.manual_seed(0)
    model = CoGenModel(cfg).train()
    g = torch.Generator().manual_seed(1)  # off the zero init, so every path carries signal
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=g) * 0.05)
    data = batch(cfg, 3, seed=2)  # tests/model/conftest.py's make_batch
    latent = torch.randn(model.geometry_shape(3), generator=g)
    fast_loss, fast = _loss_and_grads(model, data, latent)
    monkeypatch.setattr(MoTBlock, "forward", reference_block)
    ref_loss, ref = _loss_and_grads(model, data, latent)
    torch.testing.assert_close(fast_loss, ref_loss, atol=1e-6, rtol=1e-6)
    assert set(fast) == set(ref) and len(ref) == len(list(model.parameters()))
    for name, want in ref.items():
        scale = want.abs().max().clamp_min(1e-8)
        err = (fast[name] - want).abs().max() / scale
        assert err < 1e-4, f"{name}: relative gradient error {err:.2e}"
    assert any(v.abs().max() > 0 for v in ref.values())


def test_pair_table_rope_is_the_rotation():
    g = torch.Generator().manual_seed(0)
    pos = torch.rand(10, 3, generator=g) * 8
    cos, sin = rope_tables(pos, 24)
    x = torch.randn(2, 3, 10, 24, generator=g)
    want = apply_rope(x, cos, sin)
    got = apply_rope_pairs(x, *rope_pair_tables(cos, sin))
    torch.testing.assert_close(got, want, atol=1e-6, rtol=1e-6)
    # a rotation: every channel pair keeps its length
    pairs = got.unflatten(-1, (-1, 2)).norm(dim=-1)
    torch.testing.assert_close(pairs, x.unflatten(-1, (-1, 2)).norm(dim=-1), atol=1e-5, rtol=0)


def test_compiled_blocks_run_the_training_steps_only(batch):
    """``compile_blocks`` (traced by dynamo; the ``eager`` backend keeps the test fast) gives the
    eager loss, and inference without gradients never enters the compiled blocks."""
    from torch._dynamo.utils import counters

    cfg = tiny("ccm")
    torch.manual_seed(0)
    model = CoGenModel(cfg).train()
    data = batch(cfg, 2, seed=3)
    latent = torch.randn(model.geometry_shape(2), generator=torch.Generator().manual_seed(4))
    want, _ = _loss_and_grads(model, data, latent)
    torch._dynamo.reset()
    counters.clear()
    model.transformer.compile_blocks(backend="eager")
    with torch.no_grad():
        cond = model.encode_conditions(data)
        model(latent, model.layout.encode_target(data), torch.rand(2), cond)
    assert counters["stats"]["calls_captured"] == 0
    got, grads = _loss_and_grads(model, data, latent)
    assert counters["stats"]["calls_captured"] > 0
    torch.testing.assert_close(got, want, atol=1e-6, rtol=1e-6)
    assert set(grads) == {n for n, p in model.named_parameters() if p.requires_grad}
    torch._dynamo.reset()
