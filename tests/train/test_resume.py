"""A run stopped at step k and resumed ends with the weights of an uninterrupted run."""

from __future__ import annotations

import pytest
import torch

from mirascene.train.checkpoint import EMA, WEIGHTS, load_weights
from mirascene.train.loop import DataSpec, train
from mirascene.train.metrics import read_metrics


def _weights(run, name=WEIGHTS) -> dict[str, torch.Tensor]:
    return load_weights(run / name)[0]


@pytest.mark.parametrize(
    ("stage", "layout", "ema"), [("pretrain", "ccm", 0.9), ("vae", "ccm", 0.0)]
)
def test_resume_matches_uninterrupted(tmp_path, data_dir, micro, micro_cfg, stage, layout, ema):
    # 4 samples, batch 2: 2 steps per epoch; stopping at 3 stops mid-epoch
    cfg = micro_cfg(stage, layout, steps=5, ema_decay=ema, warmup_steps=1)
    model = micro(layout)
    data = DataSpec(data_dir)
    whole = train(cfg, model, data, tmp_path / "whole", progress=False)
    first = train(cfg, model, data, tmp_path / "split", stop_at=3, progress=False)
    assert first.step == 3
    second = train(cfg, model, data, tmp_path / "split", resume=True, progress=False)
    assert second.step == whole.step == 5

    a, b = _weights(tmp_path / "whole"), _weights(tmp_path / "split")
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=1e-6, rtol=0, msg=k)
    if ema:
        ea, eb = _weights(tmp_path / "whole", EMA), _weights(tmp_path / "split", EMA)
        for k in ea:
            torch.testing.assert_close(ea[k], eb[k], atol=1e-6, rtol=0, msg=k)
        assert any(not torch.equal(ea[k], a[k]) for k in a)

    def losses(run):
        return [(r["step"], r["loss"]) for r in read_metrics(run) if "loss" in r]

    assert [s for s, _ in losses(tmp_path / "split")] == [1, 2, 3, 4, 5]
    for (_, la), (_, lb) in zip(losses(tmp_path / "whole"), losses(tmp_path / "split")):
        assert la == pytest.approx(lb, abs=1e-6)


def test_training_lowers_the_loss_and_validates(tmp_path, data_dir, micro, micro_cfg):
    cfg = micro_cfg("pretrain", "ccm", steps=12, lr=1e-3, final_lr=1e-3, log_every=4)
    result = train(cfg, micro("ccm"), DataSpec(data_dir), tmp_path / "run", progress=False)
    records = [r for r in read_metrics(tmp_path / "run") if "loss" in r]
    assert records[-1]["loss"] < records[0]["loss"]
    assert records[-1]["samples_per_s"] > 0
    v = result.validation
    assert v is not None and 0 <= v.occupancy_iou <= 1 and 0 <= v.pose_iou <= 1
    assert 0 <= v.ccm_l1 <= 1


@pytest.mark.parametrize("layout", ["raw", "coord_cube"])
def test_baseline_layouts_train(tmp_path, data_dir, micro, micro_cfg, layout):
    cfg = micro_cfg("pretrain", layout, steps=2)
    result = train(cfg, micro(layout), DataSpec(data_dir), tmp_path / "run", progress=False)
    assert result.step == 2 and result.validation.ccm_l1 is None
    assert 0 <= result.validation.pose_iou <= 1


def test_refuses_to_overwrite_or_resume_nothing(tmp_path, data_dir, micro, micro_cfg):
    cfg = micro_cfg("vae", steps=1)
    with pytest.raises(ValueError, match="holds no checkpoint"):
        train(cfg, micro(), DataSpec(data_dir), tmp_path / "run", resume=True, progress=False)
    train(cfg, micro(), DataSpec(data_dir), tmp_path / "run", progress=False)
    with pytest.raises(ValueError, match="already holds a run"):
        train(cfg, micro(), DataSpec(data_dir), tmp_path / "run", progress=False)


def test_data_of_another_size_is_a_clear_error(tmp_path, data_dir, micro_cfg):
    from mirascene.model import tiny

    with pytest.raises(ValueError, match="occupancy 16\\^3 and CCM 32 px, the model expects 32"):
        train(micro_cfg("vae"), tiny(), DataSpec(data_dir), tmp_path / "run", progress=False)
