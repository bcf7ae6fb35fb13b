"""The training configuration and its presets (paper, Appendix "Training Settings").

Each field carries a docstring (the string literal below it, read by
:func:`mirascene.config.field_docs`, so ``mira-scene train --help`` shows the same text).
``paper`` holds the paper's numbers: AdamW (0.9, 0.999), lr 1e-4 (fine-tuning decays it
linearly to 5e-5), bf16, gradient clipping at 1.0, batch 4 per GPU, 10% condition dropout,
100K pre-training steps. ``tiny`` keeps every mechanism at a size that trains on two CPU cores.
"""

from __future__ import annotations

from dataclasses import dataclass

from mirascene.config import check_preset, require
from mirascene.model.config import LAYOUTS

STAGES = ("vae", "pretrain", "finetune")
"""``vae``: the sparse-structure VAE on occupancies; ``pretrain``: the co-generation model on
object-level views; ``finetune``: on scene-level (occluded) instances, from a pretrain run."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything the training loop needs besides the model config and the paths."""

    stage: str = "pretrain"
    """Which model is trained: vae, pretrain or finetune."""
    layout: str = "ccm"
    """Layout stream of the co-generation model: ccm, raw or coord_cube (ignored by vae)."""
    steps: int = 100_000
    """Optimizer steps of the run (the LR schedule spans them)."""
    batch_size: int = 4
    """Samples per step and per process (the global batch is batch_size x world size)."""
    lr: float = 1e-4
    """Base learning rate (AdamW)."""
    final_lr: float = 1e-4
    """Learning rate at the last step, reached linearly from lr (fine-tuning: 5e-5)."""
    warmup_steps: int = 0
    """Linear warm-up from 0 to lr over this many steps before the decay (0: none)."""
    betas: tuple[float, ...] = (0.9, 0.999)
    """AdamW (beta_1, beta_2)."""
    weight_decay: float = 0.0
    """AdamW decoupled weight decay of matrices and kernels (biases, norm gains and other
    vectors never decay); the paper does not give one."""
    grad_clip: float = 1.0
    """Global gradient-norm clip (0: off)."""
    condition_dropout: float = 0.1
    """Probability that a sample's geometry conditions are zeroed (classifier-free guidance)."""
    ema_decay: float = 0.0
    """Decay of an exponential moving average of the weights, saved as ema.safetensors and
    used by validation (0: no EMA)."""
    ema_warmup: bool = False
    """Warm the EMA up: step ``k`` (from 0) uses ``min(ema_decay, (1 + k) / (10 + k))``, so the
    average follows the fast early changes instead of lagging them for ~1 / (1 - decay) steps."""
    bf16: bool = True
    """bfloat16 autocast of the forward pass on CUDA; CPU always runs float32."""
    log_every: int = 100
    """Steps between metrics.jsonl lines (and TensorBoard scalars)."""
    val_every: int = 5_000
    """Steps between validations (0: only at the end)."""
    val_samples: int = 8
    """Validation samples (the first ones of the validation data)."""
    val_sampling_steps: int = 30
    """Euler steps of the sampler during validation."""
    checkpoint_every: int = 5_000
    """Steps between checkpoints of the run directory (one is always written at the end)."""
    num_workers: int = 0
    """DataLoader worker processes per training process (ignored with ``preload``)."""
    preload: bool = False
    """Read the training data into memory once and, for the co-generation stages, encode its
    latents with the frozen VAE once (:mod:`mirascene.train.preload`); ``False`` reads and
    encodes every batch at every step (same batches, same losses, slower)."""
    fused_optimizer: bool = True
    """AdamW's fused kernel (one call for all parameters) instead of its per-parameter loop."""
    compile_blocks: bool = False
    """``torch.compile`` the co-generation transformer's blocks for the training steps (one
    compiled graph serves every block; validation and sampling stay eager). Same computation,
    its elementwise ops fused: losses agree with the eager run to float rounding; about 10-14%
    more samples/s for ``tiny`` on CPU (docs/training-notes.md, experiment 4). Compiling costs
    1.5-3 minutes once per process on a shared two-core machine (seconds with inductor's cache
    warm), so it pays on runs of hundreds of steps, not on smoke tests (ignored by ``vae``)."""
    seed: int = 0
    """Seed of the initial weights, the data order and every noise draw."""

    def __post_init__(self) -> None:
        require(self, "stage", self.stage in STAGES, f"must be one of {STAGES}")
        require(self, "layout", self.layout in LAYOUTS, f"must be one of {LAYOUTS}")
        require(self, "steps", self.steps >= 1, "must be >= 1")
        require(self, "batch_size", self.batch_size >= 1, "must be >= 1")
        require(self, "lr", self.lr > 0, "must be > 0")
        require(self, "final_lr", self.final_lr >= 0, "must be >= 0")
        require(self, "warmup_steps", 0 <= self.warmup_steps < self.steps, "must be in [0, steps)")
        ok = len(self.betas) == 2 and all(0 <= b < 1 for b in self.betas)
        require(self, "betas", ok, "must be two numbers in [0, 1)")
        require(self, "weight_decay", self.weight_decay >= 0, "must be >= 0")
        require(self, "grad_clip", self.grad_clip >= 0, "must be >= 0")
        require(self, "condition_dropout", 0 <= self.condition_dropout <= 1, "must be in [0, 1]")
        require(self, "ema_decay", 0 <= self.ema_decay < 1, "must be in [0, 1)")
        for name in ("log_every", "checkpoint_every", "val_samples", "val_sampling_steps"):
            require(self, name, getattr(self, name) >= 1, "must be >= 1")
        require(self, "val_every", self.val_every >= 0, "must be >= 0")
        require(self, "num_workers", self.num_workers >= 0, "must be >= 0")


def train_preset(name: str = "paper", stage: str = "pretrain", layout: str = "ccm") -> TrainConfig:
    """``paper`` or ``tiny`` for one stage. Fine-tuning decays the learning rate linearly from
    1e-4 to 5e-5 (paper); its length is not given in the paper, we use 20K steps. ``tiny``: 2000
    steps of batch 4, validation and checkpoints every 500, 10 sampling steps, the data preloaded
    into memory."""
    check_preset(name)
    final_lr = 5e-5 if stage == "finetune" else 1e-4
    if name == "tiny":
        return TrainConfig(
            stage=stage,
            layout=layout,
            steps=2000,
            final_lr=final_lr,
            log_every=10,
            val_every=500,
            val_samples=4,
            val_sampling_steps=10,
            checkpoint_every=500,
            preload=True,
        )
    steps = 20_000 if stage == "finetune" else 100_000
    return TrainConfig(stage=stage, layout=layout, steps=steps, final_lr=final_lr)


__all__ = ["STAGES", "TrainConfig", "train_preset"]
