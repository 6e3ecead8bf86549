"""Training budgets of ``bevtraj tables``: world size and optimizer steps per model, never wall-clock.

Every model of every table trains on the same embedded world with the same recipe (the packaged
``demo`` config) for exactly ``max_steps`` optimizer steps, with a learning-rate schedule sized to
those steps (warm-up then cosine over ``max_steps``), so a seed reproduces a table on the same kind
of CPU.
``train.max_time`` is switched off. The world's splits are generated once and shared.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Budget:
    """One training budget.

    Attributes:
        name: Its name (``--budget``).
        train_scenes: Scenes of the world's train split.
        val_scenes: Scenes of the val split (every table is scored on all of them).
        world: The world's preset (``bevtraj.sim.config.WorldConfig.preset``).
        max_steps: Optimizer steps per model.
        batch_size: Windows per step.
        windows_per_epoch: Training windows per epoch (evenly spread over the train split).
        val_windows: Windows of the per-epoch validation during training.
        warmup_fraction: Share of ``max_steps`` spent in the linear warm-up.
        purpose: One line for the reports.
    """

    name: str
    train_scenes: int
    val_scenes: int
    world: str
    max_steps: int
    batch_size: int
    windows_per_epoch: int
    val_windows: int
    warmup_fraction: float = 0.1
    purpose: str = ""

    @property
    def steps_per_epoch(self) -> int:
        return math.ceil(self.windows_per_epoch / self.batch_size)

    @property
    def epochs(self) -> float:
        """Epochs that ``max_steps`` spans (the schedule's length)."""
        return self.max_steps / self.steps_per_epoch

    def overrides(self, seed: int) -> list[str]:
        """``key=value`` overrides of the training config that apply this budget."""
        return [
            f"data.options.num_scenes.train={self.train_scenes}",
            f"data.options.num_scenes.val={self.val_scenes}",
            "data.options.num_scenes.test=0",
            f"data.options.config={self.world}",
            f"data.batch_size={self.batch_size}",
            f"data.max_train_samples={self.windows_per_epoch}",
            f"data.max_val_samples={self.val_windows}",
            f"train.max_steps={self.max_steps}",
            f"train.max_epochs={math.ceil(self.epochs) + 1}",
            "train.max_time=null",
            f"train.seed={seed}",
            f"optim.schedule_epochs={self.epochs}",
            f"optim.warmup_epochs={self.warmup_fraction * self.epochs}",
            # The step settings win over the epoch ones (the demo config sets them): size them too.
            f"optim.schedule_steps={self.max_steps}",
            f"optim.warmup_steps={round(self.warmup_fraction * self.max_steps)}",
        ]

    def describe(self) -> str:
        """One line: steps, batch, world."""
        return (
            f"budget {self.name}: {self.max_steps} optimizer steps per model at batch {self.batch_size} "
            f"({self.windows_per_epoch} windows per epoch), embedded world '{self.world}' preset with "
            f"{self.train_scenes} train / {self.val_scenes} val scenes"
        )


BUDGETS: dict[str, Budget] = {
    "smoke": Budget(
        "smoke",
        2,
        1,
        "tiny",
        2,
        4,
        8,
        4,
        purpose="checks the pipeline in about a minute; numbers meaningless",
    ),
    "demo": Budget(
        "demo", 24, 6, "demo", 60, 8, 240, 48, purpose="every table in about 15 minutes on two CPU cores"
    ),
    "accuracy": Budget(
        "accuracy",
        300,
        60,
        "demo",
        900,
        8,
        1200,
        400,
        purpose="the accuracy benchmark's budget (900 steps per model), a few hours on two CPU cores",
    ),
}
"""The named budgets (``bevtraj tables --budget NAME``)."""
