"""Training (paper, Sec. "Training Pipeline" and Appendix "Training Settings"): the config and
its presets (:mod:`.config`), resumable run directories (:mod:`.checkpoint`), the seeded data
order (:mod:`.data`), torchrun plumbing (:mod:`.distributed`), validation numbers
(:mod:`.validate`) and the one explicit training loop (:mod:`.loop`)."""

from mirascene import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "config": (
            "STAGES",
            "TrainConfig",
            "train_preset",
        ),
    },
)
