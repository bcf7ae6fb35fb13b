"""Training (paper, Sec. "Training Pipeline" and Appendix "Training Settings"): the config and
its presets (:mod:`.config`), resumable run directories (:mod:`.checkpoint`), the seeded data
order (:mod:`.data`), torchrun plumbing (:mod:`.distributed`), validation numbers
(:mod:`.validate`) and the one explicit training loop (:mod:`.loop`)."""

from mirascene.train.config import STAGES, TrainConfig, train_preset

__all__ = ["STAGES", "TrainConfig", "train_preset"]
