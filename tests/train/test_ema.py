"""The weight EMA: the update against its closed form, the warm-up schedule."""

from __future__ import annotations

import pytest
import torch

from mirascene.train.config import TrainConfig
from mirascene.train.ema import ema_decay_at, update_ema


def test_ema_update_matches_closed_form():
    g = torch.Generator().manual_seed(0)
    w = [{"a": torch.randn(4, 3, generator=g), "n": torch.tensor(k)} for k in range(5)]
    ema = {"a": w[0]["a"].clone(), "n": torch.tensor(0)}
    d = 0.9
    for k in range(1, 5):
        update_ema(ema, w[k], d)
    # e_4 = d^4 w_0 + sum_k (1 - d) d^(4 - k) w_k
    want = d**4 * w[0]["a"] + sum((1 - d) * d ** (4 - k) * w[k]["a"] for k in range(1, 5))
    torch.testing.assert_close(ema["a"], want)
    assert int(ema["n"]) == 4  # integer buffers are copied


@pytest.mark.parametrize("warmup", [False, True])
def test_ema_decay_schedule(warmup):
    cfg = TrainConfig(ema_decay=0.999, ema_warmup=warmup)
    got = [ema_decay_at(cfg, k) for k in (0, 10, 90, 10_000)]
    if not warmup:
        assert got == [0.999] * 4
    else:
        assert got[:3] == pytest.approx([0.1, 11 / 20, 91 / 100])
        assert got[3] == 0.999  # capped at the decay
