"""Optimizer settings and the per-step linear warm-up then cosine decay of the learning rate.

The rate is a pure function of the optimizer step (``trainer.global_step``), so an interrupted run
that resumes from any checkpoint, mid-epoch included, continues on exactly the same curve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class OptimConfig:
    """Optimizer and learning-rate schedule (defaults: the paper, Sec. IV-B).

    Attributes:
        lr: Peak learning rate (after the warm-up).
        final_lr: Rate at the end of the cosine.
        weight_decay: AdamW weight decay.
        beta1: AdamW beta1.
        beta2: AdamW beta2.
        warmup_epochs: Linear warm-up length in epochs (fractions allowed; stepped per batch).
        schedule_epochs: Epochs from the start until the cosine reaches ``final_lr``.
        warmup_steps: The warm-up in optimizer steps instead (-1: use ``warmup_epochs``).
        schedule_steps: The whole schedule in optimizer steps instead (-1: use ``schedule_epochs``);
            step budgets (``train.max_steps``) reproduce on any dataset size and machine.
        grad_clip: Gradient-norm clipping threshold (0 = off; the authors used 5).
    """

    lr: float = 1e-4
    final_lr: float = 5e-6
    weight_decay: float = 0.01
    beta1: float = 0.9
    beta2: float = 0.999
    warmup_epochs: float = 3.0
    schedule_epochs: float = 15.0
    warmup_steps: int = -1
    schedule_steps: int = -1
    grad_clip: float = 5.0

    def schedule(self, steps_per_epoch: int) -> WarmupCosine:
        """The learning-rate curve; the step settings, when given, replace the epoch ones."""
        per_epoch = WarmupCosine.from_epochs(
            self.lr, self.final_lr, self.warmup_epochs, self.schedule_epochs, steps_per_epoch
        )
        warmup = self.warmup_steps if self.warmup_steps >= 0 else per_epoch.warmup_steps
        total = self.schedule_steps if self.schedule_steps >= 0 else per_epoch.total_steps
        return WarmupCosine(self.lr, self.final_lr, warmup, max(total, warmup))


@dataclass(frozen=True)
class WarmupCosine:
    """lr(step): 0 -> ``peak_lr`` linearly over ``warmup_steps``, then cosine down to ``final_lr``.

    The paper: 0 -> 1e-4 over 3 epochs, cosine to 5e-6 at the end of epoch 15 (per step here; the
    authors' release stepped per epoch). After ``total_steps`` the rate stays at ``final_lr``.

    Attributes:
        peak_lr: Rate reached at the end of the warm-up.
        final_lr: Rate at ``total_steps``.
        warmup_steps: Optimizer steps of the warm-up (0 = start at the peak).
        total_steps: Optimizer steps of warm-up plus cosine (>= warmup_steps).
    """

    peak_lr: float
    final_lr: float
    warmup_steps: int
    total_steps: int

    def __post_init__(self) -> None:
        if not (self.peak_lr > 0 and math.isfinite(self.peak_lr)):
            raise ValueError(f"peak_lr must be a positive number, got {self.peak_lr}")
        if not 0 <= self.final_lr <= self.peak_lr:
            raise ValueError(f"final_lr must be in [0, peak_lr={self.peak_lr}], got {self.final_lr}")
        if self.warmup_steps < 0 or self.total_steps < self.warmup_steps:
            raise ValueError(
                f"need 0 <= warmup_steps <= total_steps, got warmup_steps={self.warmup_steps}, "
                f"total_steps={self.total_steps}"
            )

    def __call__(self, step: int) -> float:
        """Learning rate for the optimizer step ``step`` (0 = the first update)."""
        if step < 0:
            raise ValueError(f"step must be >= 0, got {step}")
        if step < self.warmup_steps:
            # (step + 1) so that the first update is not a no-op at lr = 0.
            return self.peak_lr * (step + 1) / self.warmup_steps
        if step >= self.total_steps:
            return self.final_lr
        progress = (step - self.warmup_steps) / (self.total_steps - self.warmup_steps)
        return self.final_lr + 0.5 * (self.peak_lr - self.final_lr) * (1.0 + math.cos(math.pi * progress))

    @staticmethod
    def from_epochs(
        peak_lr: float, final_lr: float, warmup_epochs: float, total_epochs: float, steps_per_epoch: int
    ) -> WarmupCosine:
        """Build from epoch counts (fractions allowed) and the optimizer steps per epoch."""
        if steps_per_epoch < 1:
            raise ValueError(f"steps_per_epoch must be >= 1, got {steps_per_epoch}")
        if warmup_epochs < 0 or total_epochs < warmup_epochs:
            raise ValueError(
                f"need 0 <= warmup_epochs <= epochs, got warmup_epochs={warmup_epochs}, epochs={total_epochs}"
            )
        return WarmupCosine(
            peak_lr=peak_lr,
            final_lr=final_lr,
            warmup_steps=round(warmup_epochs * steps_per_epoch),
            total_steps=round(total_epochs * steps_per_epoch),
        )
