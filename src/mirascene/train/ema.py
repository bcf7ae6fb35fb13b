"""The exponential moving average of the weights that validation uses and checkpoints ship.

After optimizer step ``k`` (from 0), every floating tensor follows
``e <- d_k e + (1 - d_k) w`` with ``d_k = ema_decay``, or with ``ema_warmup``
``d_k = min(ema_decay, (1 + k) / (10 + k))``; integer buffers are copied.
"""

from __future__ import annotations

import torch

from mirascene.train.config import TrainConfig


def ema_decay_at(config: TrainConfig, step: int) -> float:
    """``d_k`` of step ``k`` (0-based)."""
    if not config.ema_warmup:
        return config.ema_decay
    return min(config.ema_decay, (1.0 + step) / (10.0 + step))


@torch.no_grad()
def update_ema(
    ema: dict[str, torch.Tensor], weights: dict[str, torch.Tensor], decay: float
) -> None:
    """``ema[k] <- decay ema[k] + (1 - decay) weights[k]`` in place (a copy for integer ones)."""
    floats = [k for k, v in weights.items() if v.dtype.is_floating_point]
    if floats:
        torch._foreach_lerp_([ema[k] for k in floats], [weights[k] for k in floats], 1.0 - decay)
    for k, v in weights.items():
        if not v.dtype.is_floating_point:
            ema[k].copy_(v)


__all__ = ["ema_decay_at", "update_ema"]
