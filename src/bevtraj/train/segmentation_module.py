"""LightningModule of the sensor encoder's pre-training on BEV map segmentation (paper Sec. IV-B).

The loop, gradient clipping, device placement and progress bar are Lightning's; the learning rate
follows :class:`~bevtraj.train.schedule.WarmupCosine` per optimizer step, set before every step as
:class:`~bevtraj.train.module.BEVTrajModule` does. After every validation pass the epoch's metrics
(mean train loss, per-class IoU, validation loss) are appended to :attr:`SegmentationModule.history`
and handed to ``on_epoch``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import lightning.pytorch as pl
import numpy as np
import torch

from bevtraj.data.schema import Batch, DataError
from bevtraj.model.sensor_encoder.seg_head import CLASS_NAMES, iou_counts, iou_from_counts, labels_to_grid
from bevtraj.train.optimizer import adamw, mixed_precision
from bevtraj.train.schedule import WarmupCosine

if TYPE_CHECKING:
    from bevtraj.train.pretrain import PretrainConfig, SegmentationModel

EpochHook = Callable[[int, dict[str, float]], None]
"""Called with (epoch, metrics) after each epoch's validation."""


def bev_labels(batch: Batch) -> torch.Tensor:
    """The batch's BEV label raster; a clear error when the source gave none."""
    if batch.bev_labels is None:
        raise DataError(
            f"pretraining needs BEV labels but batch {batch.sample_ids[:2]} has none "
            "(the source must provide Scene.bev_labels)"
        )
    return batch.bev_labels


class SegmentationModule(pl.LightningModule):
    """Trains a :class:`~bevtraj.train.pretrain.SegmentationModel` (encoder + head) with AdamW.

    Args:
        model: Sensor encoder + segmentation head.
        cfg: Learning rates, weight decay, warm-up share, IoU threshold.
        on_epoch: Called with (epoch, metrics) after each validation.
    """

    def __init__(
        self, model: SegmentationModel, cfg: PretrainConfig, on_epoch: EpochHook | None = None
    ) -> None:
        super().__init__()
        self.model = model
        self.cfg = cfg
        self.on_epoch = on_epoch
        self.schedule: WarmupCosine | None = None
        self.history: list[dict[str, float]] = []
        self._train_losses: list[float] = []
        self._val_losses: list[float] = []
        self._inter: torch.Tensor | None = None
        self._union: torch.Tensor | None = None

    def configure_optimizers(self) -> torch.optim.Optimizer:
        return adamw(
            self.model.parameters(),
            lr=self.cfg.lr,
            weight_decay=self.cfg.weight_decay,
            allow_fused=not mixed_precision(self),
        )

    def on_train_start(self) -> None:
        batches = self.trainer.num_training_batches
        if math.isfinite(batches):  # a loader without a length trains at the constant peak rate
            total = self.cfg.epochs * int(batches)
            self.schedule = WarmupCosine(
                self.cfg.lr, self.cfg.final_lr, round(self.cfg.warmup_fraction * total), total
            )

    def on_train_batch_start(self, batch: Batch, batch_idx: int) -> None:
        lr = self.schedule(int(self.trainer.global_step)) if self.schedule is not None else self.cfg.lr
        for optimizer in self.trainer.optimizers:
            for group in optimizer.param_groups:
                group["lr"] = lr

    def on_train_epoch_start(self) -> None:
        self._train_losses = []

    def training_step(self, batch: Batch, batch_idx: int) -> torch.Tensor:
        loss = self.model.head.loss(self.model(batch), bev_labels(batch))
        if not torch.isfinite(loss):
            raise FloatingPointError(
                f"pretrain: non-finite loss at step {self.trainer.global_step} (batch {batch.sample_ids[:2]})"
            )
        self._train_losses.append(float(loss.detach()))
        self.log("loss", loss.detach(), prog_bar=True, batch_size=len(batch.sample_ids))
        return loss

    def on_validation_epoch_start(self) -> None:
        self._val_losses, self._inter, self._union = [], None, None

    def validation_step(self, batch: Batch, batch_idx: int) -> None:
        logits = self.model(batch)
        labels = labels_to_grid(bev_labels(batch), logits.shape[-1])
        self._val_losses.append(float(self.model.head.loss(logits, labels)))
        inter, union = iou_counts(torch.sigmoid(logits), labels, self.cfg.threshold)
        self._inter = inter if self._inter is None else self._inter + inter
        self._union = union if self._union is None else self._union + union

    def on_validation_epoch_end(self) -> None:
        if self.trainer.sanity_checking:
            return
        if not self._train_losses:
            raise DataError("pretrain: the training set is empty")
        metrics = {"epoch": float(self.current_epoch + 1), "train_loss": float(np.mean(self._train_losses))}
        metrics.update({f"val_{k}": v for k, v in self.validation_metrics().items()})
        self.history.append(metrics)
        if self.on_epoch is not None:
            self.on_epoch(self.current_epoch + 1, metrics)

    def validation_metrics(self) -> dict[str, float]:
        """Per-class IoU (keys ``CLASS_NAMES``), their mean (``mean_iou``, NaN classes skipped), ``loss``."""
        if self._inter is None or self._union is None:
            raise DataError("pretrain: the validation set is empty")
        ious = iou_from_counts(self._inter, self._union)
        out = {name: v for name, v in zip(CLASS_NAMES, ious, strict=True)}
        seen = [v for v in ious if not math.isnan(v)]
        out["mean_iou"] = float(np.mean(seen)) if seen else float("nan")
        out["loss"] = float(np.mean(self._val_losses))
        return out
