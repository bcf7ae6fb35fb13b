"""Rectified flow for both streams (paper, Appendix "Rectified Flow Background", "Training
Settings"): the objective, condition dropout and the guided Euler sampler. Kept outside the model.

Convention: ``x_t = (1 - t) x0 + t eps`` with ``t = 0`` data and ``t = 1`` noise; the network
predicts the velocity ``v = eps - x0``; the sampler integrates ``dx/dt = v`` from ``t = 1`` to
``t = 0``. Both streams share one ``t`` per sample and draw independent noise. Everything random
comes from an optional ``torch.Generator`` (on the tensors' device), so runs are reproducible.

Classifier-free guidance acts on the geometry stream only: the unconditional pass zeroes the
geometry condition tokens and keeps the layout conditions (cross-attention tokens and crop
pixels), and the layout stream takes the conditional prediction.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from mirascene.model.config import FlowConfig
from mirascene.model.mot import CoGenModel, Conditions, MoTOutput


def _randn(shape, like: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    return torch.randn(shape, generator=generator, device=like.device, dtype=like.dtype)


def interpolate(x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """``x_t = (1 - t) x0 + t eps`` with ``t (B,)`` broadcast over the trailing axes."""
    t = t.to(x0.dtype).view(-1, *([1] * (x0.dim() - 1)))
    return (1 - t) * x0 + t * noise


def velocity_target(x0: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """``v = eps - x0``."""
    return noise - x0


def sample_timesteps(
    batch_size: int,
    config: FlowConfig,
    generator: torch.Generator | None = None,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """``(B,)`` logit-normal times ``t = sigmoid(m + s n)``."""
    n = torch.randn(batch_size, generator=generator, device=device)
    return torch.sigmoid(config.logit_mean + config.logit_std * n)


def drop_geometry_conditions(cond: Conditions, drop: torch.Tensor) -> Conditions:
    """Zero the geometry condition tokens of the samples where ``drop (B,)`` is true; layout
    conditions are kept."""
    keep = (~drop.bool()).to(cond.geometry.device, cond.geometry.dtype).view(-1, 1, 1)
    return dataclasses.replace(cond, geometry=cond.geometry * keep)


def condition_dropout(
    cond: Conditions, probability: float, generator: torch.Generator | None = None
) -> Conditions:
    """Training-time dropout for CFG: each sample's geometry conditions are zeroed with
    ``probability`` (0.1 in the paper)."""
    b = cond.geometry.shape[0]
    u = torch.rand(b, generator=generator, device=cond.geometry.device)
    return drop_geometry_conditions(cond, u < probability)


@dataclass(frozen=True)
class FlowLoss:
    total: torch.Tensor
    """``lambda_1 geometry + lambda_2 layout``, a scalar."""
    geometry: torch.Tensor
    """Mean squared velocity error over the latent."""
    layout: torch.Tensor
    """Mean squared velocity error over the layout elements (valid CCM pixels only)."""


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``(pred - target)^2`` over the elements where ``mask`` (broadcast) is 1; a batch
    without any valid element gives 0."""
    err = (pred.float() - target.float()).pow(2)
    if mask is None:
        return err.mean()
    m = mask.to(err.dtype).expand_as(err)
    return (err * m).sum() / m.sum().clamp_min(1.0)


def flow_loss(
    model: CoGenModel,
    batch: dict,
    latent: torch.Tensor,
    config: FlowConfig,
    generator: torch.Generator | None = None,
) -> FlowLoss:
    """The co-generation objective ``L = l1 L_geo + l2 L_layout`` on one batch.

    Args:
        model: the co-generation model.
        batch: a collated ``SampleDataset`` batch (keys in :mod:`mirascene.model.mot`).
        latent: ``(B, C, D, D, D)`` clean geometry latent, the VAE encoding of
            ``batch["occupancy"]`` (its posterior mean or a sample).
        config: weights, timestep density and condition dropout.
        generator: source of dropout, times and noise, in that order.
    """
    cond = model.encode_conditions(batch)
    if config.condition_dropout > 0:
        cond = condition_dropout(cond, config.condition_dropout, generator)
    x0_layout = model.layout.encode_target(batch).to(latent.dtype)
    t = sample_timesteps(latent.shape[0], config, generator, latent.device)
    eps_g = _randn(latent.shape, latent, generator)
    eps_l = _randn(x0_layout.shape, x0_layout, generator)
    pred = model(interpolate(latent, eps_g, t), interpolate(x0_layout, eps_l, t), t, cond)
    geo = masked_mse(pred.geometry, velocity_target(latent, eps_g), None)
    lay = masked_mse(pred.layout, velocity_target(x0_layout, eps_l), model.layout.loss_mask(batch))
    return FlowLoss(config.geometry_weight * geo + config.layout_weight * lay, geo, lay)


def timesteps(steps: int, shift: float = 1.0, device=None) -> torch.Tensor:
    """``(steps + 1,)`` times from 1 to 0, uniform then shifted by
    ``t' = shift t / (1 + (shift - 1) t)``."""
    t = torch.linspace(1.0, 0.0, steps + 1, dtype=torch.float64, device=device)
    return shift * t / (1 + (shift - 1) * t)


Velocity = Callable[[Sequence[torch.Tensor], torch.Tensor], Sequence[torch.Tensor]]
"""``velocity(xs, t)``: velocities of the states ``xs`` at the time ``t`` (a 0-d tensor)."""


def euler(
    velocity: Velocity, states: Sequence[torch.Tensor], times: torch.Tensor
) -> tuple[torch.Tensor, ...]:
    """Integrate ``dx/dt = velocity(x, t)`` with explicit Euler over ``times`` (decreasing):
    ``x <- x + (t_next - t) v(x, t)``."""
    xs = tuple(states)
    for t, t_next in itertools.pairwise(times):
        vs = velocity(xs, t)
        xs = tuple(x + (t_next - t).to(x.dtype) * v for x, v in zip(xs, vs))
    return xs


def guided_velocity(
    model: CoGenModel,
    geometry: torch.Tensor,
    layout: torch.Tensor,
    t: torch.Tensor,
    cond: Conditions,
    guidance_scale: float,
) -> MoTOutput:
    """Velocities with classifier-free guidance on the geometry stream.

    ``geometry = v_u + w (v_c - v_u)`` where ``v_u`` comes from the pass with zeroed geometry
    conditions; ``layout`` is the conditional prediction. ``w = 1`` runs only the conditional
    pass (its prediction is returned as is). Conditional and unconditional passes share one
    batch of ``2 B``."""
    b = geometry.shape[0]
    t = t.to(geometry.dtype).expand(b) if t.dim() == 0 else t
    if guidance_scale == 1.0:
        return model(geometry, layout, t, cond)
    both = Conditions(
        torch.cat([torch.zeros_like(cond.geometry), cond.geometry]),
        torch.cat([cond.layout, cond.layout]),
        None if cond.pixels is None else torch.cat([cond.pixels, cond.pixels]),
    )
    out = model(torch.cat([geometry, geometry]), torch.cat([layout, layout]), t.repeat(2), both)
    v_u, v_c = out.geometry.chunk(2)
    return MoTOutput(v_u + guidance_scale * (v_c - v_u), out.layout[b:])


@dataclass(frozen=True)
class Sample:
    """The sampler's result at ``t = 0``."""

    geometry: torch.Tensor
    """``(B, C, D, D, D)`` latent; decode with ``SparseStructureVAE.decode``."""
    layout: torch.Tensor
    """Layout sample; decode with ``model.layout.decode`` (the CCM: ``(B, 3, R, R)``)."""


@torch.no_grad()
def sample(
    model: CoGenModel,
    cond: Conditions,
    steps: int | None = None,
    guidance_scale: float | None = None,
    shift: float | None = None,
    generator: torch.Generator | None = None,
    layout_temperature: float | None = None,
) -> Sample:
    """Draw one joint sample per condition: Gaussian noise for both streams (geometry first,
    from ``generator``; the layout's scaled by ``tau = layout_temperature``), ``steps`` Euler
    steps of :func:`guided_velocity` from ``t = 1`` to 0. ``steps``, ``guidance_scale``,
    ``shift`` and ``layout_temperature`` default to ``model.config.flow`` (``paper``: 30
    steps, scale 3.0, no shift, ``tau = 1``)."""
    flow = model.config.flow
    steps = flow.steps if steps is None else steps
    guidance_scale = flow.guidance_scale if guidance_scale is None else guidance_scale
    shift = flow.shift if shift is None else shift
    tau = flow.layout_temperature if layout_temperature is None else float(layout_temperature)
    b = cond.geometry.shape[0]
    ref = cond.geometry
    x_g = _randn(model.geometry_shape(b), ref, generator)
    x_l = _randn(model.layout_shape(b), ref, generator)
    if tau != 1.0:
        x_l = tau * x_l

    def velocity(xs, t):
        out = guided_velocity(model, xs[0], xs[1], t, cond, guidance_scale)
        return out.geometry, out.layout

    g, lay = euler(velocity, (x_g, x_l), timesteps(steps, shift, ref.device))
    return Sample(g, lay)


__all__ = [
    "FlowLoss",
    "Sample",
    "condition_dropout",
    "drop_geometry_conditions",
    "euler",
    "flow_loss",
    "guided_velocity",
    "interpolate",
    "masked_mse",
    "sample",
    "sample_timesteps",
    "timesteps",
    "velocity_target",
]
