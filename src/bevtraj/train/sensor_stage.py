"""The first training stage shared by the demo and the tables: pre-train the sensor encoder, then
train BEVTraj on top of it with the encoder kept fixed (its BEV cached per frame).

The recipe: map segmentation on the train split's frames (:func:`bevtraj.train.pretrain.pretrain`;
the demo's and the tables' plan is :data:`DEFAULT_PRETRAIN`), saved as
``<out>/pretrain/sensor_pretrain.ckpt``, then
``train.sensor_init=<that file> train.freeze_sensor=true`` for every model that reads sensors.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from bevtraj.model.sensor_encoder.seg_head import SEG_LOSSES

PRETRAIN_FILE: Final = "sensor_pretrain.ckpt"


@dataclass(frozen=True)
class PretrainPlan:
    """Sensor-encoder pre-training (map segmentation on the train split's frames).

    Attributes:
        epochs: Passes over the train frames.
        batch_size: Frames per step.
        lr: Peak learning rate (AdamW, warm-up then cosine).
        loss: ``"focal"`` (BEVFusion's) or ``"bce"`` (per-class sigmoid cross-entropy).
    """

    epochs: int = 1
    batch_size: int = 4
    lr: float = 2e-3
    loss: str = "focal"

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or not self.lr > 0:
            raise ValueError(f"PretrainPlan: epochs and batch_size must be >= 1 and lr > 0, got {self}")
        if self.loss not in SEG_LOSSES:
            raise ValueError(f"PretrainPlan: loss must be one of {SEG_LOSSES}, got {self.loss!r}")

    def describe(self) -> str:
        """E.g. ``"2 epochs of map segmentation (1 frame a step, bce loss)"``."""
        epochs = f"{self.epochs} epoch{'s' if self.epochs > 1 else ''}"
        frames = f"{self.batch_size} frame{'s' if self.batch_size > 1 else ''} a step"
        return f"{epochs} of map segmentation ({frames}, {self.loss} loss)"


DEFAULT_PRETRAIN: Final = PretrainPlan(epochs=2, batch_size=1, loss="bce")
"""The demo's and the tables' plan: two epochs of single frames with plain BCE, the BEV worth the
most to BEVTraj per second of pre-training among the plans measured (docs/training.md, "The
pre-training recipe")."""


def pretrain_checkpoint(out: Path) -> Path:
    """Where a run folder ``out`` keeps its pre-trained sensor encoder."""
    return Path(out) / "pretrain" / PRETRAIN_FILE


def frozen_sensor_overrides(checkpoint: Path) -> list[str]:
    """The overrides that train on top of a pre-trained encoder kept fixed."""
    return [f"train.sensor_init={checkpoint}", "train.freeze_sensor=true"]


def pretrain_sensor_encoder(cfg: Any, path: Path, plan: PretrainPlan, progress: bool) -> dict[str, float]:
    """Pre-train ``cfg.sensor`` on map segmentation of ``cfg.data``'s train frames into ``path``.

    Args:
        cfg: The ExperimentConfig of the model that will use the encoder (its data and sensor sections).
        path: Checkpoint file to write (atomically, by :func:`bevtraj.train.pretrain.pretrain`).
        plan: Epochs, batch size and learning rate.
        progress: Show progress bars.

    Returns:
        The last epoch's validation metrics (``val_`` prefix dropped), e.g. ``{"mIoU": ...}``.
    """
    from bevtraj.train.pretrain import PretrainConfig, frame_loader, pretrain

    data = cfg.data
    loaders = [
        frame_loader(
            data.source,
            data.root,
            split,
            plan.batch_size,
            shuffle=split == data.train_split,
            seed=cfg.train.seed,
            source_options=dict(data.options),
            mode=cfg.sensor.mode,
            progress=progress,
            cache_size=data.cache_size,  # the demo keeps its whole world decoded
        )
        for split in (data.train_split, data.val_split)
    ]
    pre = PretrainConfig(
        encoder=cfg.sensor, epochs=plan.epochs, lr=plan.lr, loss=plan.loss, seed=cfg.train.seed
    )
    print(f"\n== pre-training the sensor encoder: {plan.describe()} ==", flush=True)
    result = pretrain(pre, loaders[0], loaders[1], out=path, progress=progress)
    last = result.history[-1]
    return {k[len("val_") :]: float(v) for k, v in last.items() if k.startswith("val_")}
