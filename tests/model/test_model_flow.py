"""Rectified flow: objective, condition dropout, guidance and the Euler sampler."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from mirascene.model import (
    CoGenModel,
    FlowConfig,
    SparseStructureVAE,
    condition_dropout,
    drop_geometry_conditions,
    euler,
    flow_loss,
    guided_velocity,
    sample,
    timesteps,
)
from mirascene.model.config import tiny
from mirascene.model.flow import interpolate, masked_mse, sample_timesteps, velocity_target


def _setup(micro, batch, perturbed, b=2, **transformer):
    torch.manual_seed(0)
    model = perturbed(CoGenModel(micro(**transformer)), seed=1).eval()
    g = torch.Generator().manual_seed(2)
    xg = torch.randn(model.geometry_shape(b), generator=g)
    xl = torch.randn(model.layout_shape(b), generator=g)
    with torch.no_grad():
        cond = model.encode_conditions(batch(model.config, b))
    return model, cond, xg, xl


def test_interpolation_and_target():
    x0, eps = torch.randn(3, 4), torch.randn(3, 4)
    t = torch.tensor([0.0, 0.25, 1.0])
    xt = interpolate(x0, eps, t)
    assert torch.equal(xt[0], x0[0]) and torch.equal(xt[2], eps[2])
    torch.testing.assert_close(xt[1], 0.75 * x0[1] + 0.25 * eps[1])
    assert torch.equal(velocity_target(x0, eps), eps - x0)


def test_logit_normal_timesteps_are_seeded():
    cfg = FlowConfig(logit_mean=0.5, logit_std=1.0)
    a = sample_timesteps(20000, cfg, torch.Generator().manual_seed(0))
    b = sample_timesteps(20000, cfg, torch.Generator().manual_seed(0))
    assert torch.equal(a, b) and bool(((a > 0) & (a < 1)).all())
    logit = torch.log(a / (1 - a))
    assert abs(logit.mean().item() - 0.5) < 0.03 and abs(logit.std().item() - 1.0) < 0.03


def test_condition_dropout_zeroes_geometry_only(micro, batch, perturbed):
    _, cond, _, _ = _setup(micro, batch, perturbed, b=2)
    dropped = drop_geometry_conditions(cond, torch.tensor([True, False]))
    assert torch.all(dropped.geometry[0] == 0) and torch.equal(
        dropped.geometry[1], cond.geometry[1]
    )
    assert dropped.layout is cond.layout and dropped.pixels is cond.pixels
    big = dataclasses.replace(cond, geometry=torch.ones(4000, 1, 1))
    out = condition_dropout(big, 0.1, torch.Generator().manual_seed(0))
    again = condition_dropout(big, 0.1, torch.Generator().manual_seed(0))
    assert torch.equal(out.geometry, again.geometry)
    assert abs((out.geometry == 0).float().mean().item() - 0.1) < 0.02


def test_guidance_scale_one_is_the_conditional_prediction(micro, batch, perturbed):
    model, cond, xg, xl = _setup(micro, batch, perturbed)
    t = torch.tensor([0.3, 0.8])
    with torch.no_grad():
        conditional = model(xg, xl, t, cond)
        guided = guided_velocity(model, xg, xl, t, cond, guidance_scale=1.0)
        unconditional = model(xg, xl, t, drop_geometry_conditions(cond, torch.ones(2).bool()))
        scaled = guided_velocity(model, xg, xl, t, cond, guidance_scale=3.0)
    assert torch.equal(guided.geometry, conditional.geometry)
    assert torch.equal(guided.layout, conditional.layout)
    # w != 1: geometry extrapolates from the unconditional pass, layout stays conditional
    expect = unconditional.geometry + 3.0 * (conditional.geometry - unconditional.geometry)
    torch.testing.assert_close(scaled.geometry, expect, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(scaled.layout, conditional.layout, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(unconditional.geometry, conditional.geometry, atol=1e-4)


@pytest.mark.parametrize("steps, shift", [(30, 1.0), (7, 3.0)])
def test_euler_on_the_exact_velocity_field_lands_on_the_target(steps, shift):
    """For a point-mass target ``x0`` the exact rectified-flow field is ``v = (x - x0) / t``."""
    g = torch.Generator().manual_seed(0)
    targets = (torch.randn(2, 8, 4, 4, 4, generator=g), torch.randn(2, 3, 16, 16, generator=g))
    noise = tuple(torch.randn(x.shape, generator=g) for x in targets)

    def exact(xs, t):
        return tuple((x - x0) / t.to(x.dtype) for x, x0 in zip(xs, targets))

    times = timesteps(steps, shift)
    assert times[0] == 1 and times[-1] == 0 and bool((times[1:] < times[:-1]).all())
    out = euler(exact, noise, times)
    for x, x0 in zip(out, targets):
        torch.testing.assert_close(x, x0, atol=1e-5, rtol=0)


def test_sample_is_seeded(micro, batch, perturbed):
    model, cond, _, _ = _setup(micro, batch, perturbed)
    a = sample(model, cond, steps=3, guidance_scale=3.0, generator=torch.Generator().manual_seed(7))
    b = sample(model, cond, steps=3, guidance_scale=3.0, generator=torch.Generator().manual_seed(7))
    c = sample(model, cond, steps=3, guidance_scale=3.0, generator=torch.Generator().manual_seed(8))
    assert torch.equal(a.geometry, b.geometry) and torch.equal(a.layout, b.layout)
    assert not torch.equal(a.geometry, c.geometry)
    assert a.geometry.shape == model.geometry_shape(2) and a.layout.shape == model.layout_shape(2)


def test_layout_temperature_scales_only_the_layout_noise(micro, batch, perturbed):
    """``tau`` multiplies the layout stream's starting noise, nothing else: the sampler equals
    Euler over guided velocities from ``(eps_g, tau eps_l)`` drawn in the sampler's order."""
    model, cond, _, _ = _setup(micro, batch, perturbed)
    for tau in (0.0, 0.5, 1.0):
        got = sample(
            model,
            cond,
            steps=3,
            guidance_scale=2.0,
            layout_temperature=tau,
            generator=torch.Generator().manual_seed(7),
        )
        g = torch.Generator().manual_seed(7)
        xg = torch.randn(model.geometry_shape(2), generator=g)
        xl = tau * torch.randn(model.layout_shape(2), generator=g)

        def velocity(xs, t):
            out = guided_velocity(model, xs[0], xs[1], t, cond, 2.0)
            return out.geometry, out.layout

        with torch.no_grad():
            want = euler(velocity, (xg, xl), timesteps(3, 1.0, xg.device))
        torch.testing.assert_close(got.geometry, want[0], atol=1e-6, rtol=0)
        torch.testing.assert_close(got.layout, want[1], atol=1e-6, rtol=0)
    # the default is the config's, 1 unless set
    a = sample(model, cond, steps=3, generator=torch.Generator().manual_seed(7))
    b = sample(
        model, cond, steps=3, layout_temperature=1.0, generator=torch.Generator().manual_seed(7)
    )
    assert torch.equal(a.layout, b.layout)
    with pytest.raises(ValueError, match="layout_temperature"):
        FlowConfig(layout_temperature=-0.1)


def test_ccm_loss_ignores_invalid_pixels(micro, batch, perturbed):
    model, _, _, _ = _setup(micro, batch, perturbed)
    b = batch(model.config, 2)
    latent = torch.randn(model.geometry_shape(2), generator=torch.Generator().manual_seed(0))
    cfg = FlowConfig()
    with torch.no_grad():
        base = flow_loss(model, b, latent, cfg, torch.Generator().manual_seed(1))
        edited = dict(b, ccm=torch.where(b["ccm_valid"], b["ccm"], 0.4))
        same = flow_loss(model, edited, latent, cfg, torch.Generator().manual_seed(1))
        moved = flow_loss(
            model, dict(b, ccm=b["ccm"] + 0.1), latent, cfg, torch.Generator().manual_seed(1)
        )
    assert torch.equal(base.layout, same.layout) and torch.equal(base.total, same.total)
    assert not torch.equal(base.layout, moved.layout)
    torch.testing.assert_close(base.total, base.geometry + base.layout)
    assert masked_mse(torch.ones(2, 3), torch.zeros(2, 3), torch.zeros(2, 1)) == 0


def test_tiny_overfits_one_sample(batch):
    """The ``tiny`` model fits one sample under a fixed draw of times and noise: the loss falls
    by 10x (in about a minute on two CPU cores; timings live in benchmarks/model.py).

    (Fresh noise every step would measure the irreducible flow-matching variance instead; a
    fixed draw is the usual "overfit one batch" check of model, loss and gradients together.)
    """
    torch.manual_seed(0)
    cfg = tiny()
    model = CoGenModel(cfg).train()
    vae = SparseStructureVAE(cfg.vae)
    one = batch(cfg, 1, seed=3)
    two = {k: v.expand(2, *v.shape[1:]) for k, v in one.items()}  # two draws of one sample
    with torch.no_grad():
        latent = vae.encode(two["occupancy"]).mean
    flow = FlowConfig(condition_dropout=0.0)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    g = torch.Generator()
    losses = []
    for _ in range(300):
        g.manual_seed(0)
        loss = flow_loss(model, two, latent, flow, g).total
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        if losses[-1] < losses[0] / 20:
            break
    assert losses[-1] < losses[0] / 10, (losses[0], losses[-1], len(losses))
