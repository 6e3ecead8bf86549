"""The LightningModule that trains any model with the BEVTraj interface.

The wrapped model provides ``forward(batch) -> Prediction`` and ``loss(pred, batch) -> dict`` with
a ``"total"`` entry (``bevtraj.model.bevtraj.BEVTraj`` and the MLP baseline do). The module adds
AdamW (fused where allowed, :mod:`bevtraj.train.optimizer`), the per-step warm-up + cosine learning
rate, loss logging, training diagnostics (:mod:`bevtraj.train.diagnostics`, under ``diag/``) and
the paper's validation metrics on the target as exact epoch means, summed across processes
(:class:`~bevtraj.train.val_metrics.PaperMetrics`). With ``freeze_sensor`` the model's sensor
encoder stays in eval mode without gradients and its BEV is computed once per sensor frame
(:class:`~bevtraj.train.bev_cache.FrozenBEVCache`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import lightning.pytorch as pl
import torch
from torch import nn

from bevtraj.data.schema import Batch
from bevtraj.prediction import Prediction
from bevtraj.train.bev_cache import FrozenBEVCache
from bevtraj.train.checkpoint import CONFIG_KEY, FORMAT_KEY, FORMAT_VERSION
from bevtraj.train.diagnostics import (
    goal_response,
    loss_gradient_norms,
    mode_agreement,
    mode_entropy,
    modes_behind,
    sigma_statistics,
)
from bevtraj.train.optimizer import adamw, mixed_precision
from bevtraj.train.schedule import OptimConfig, WarmupCosine
from bevtraj.train.val_metrics import PaperMetrics

if TYPE_CHECKING:
    from bevtraj.train.config import ExperimentConfig

MONITOR = "val/minFDE10"
"""The metric that picks the best checkpoint (lower is better)."""


class BEVTrajModule(pl.LightningModule):
    """Lightning wrapper of a trajectory model.

    Args:
        model: ``forward(batch) -> Prediction``, ``loss(pred, batch) -> {"total": ..., ...}``.
        optim: Optimizer and schedule settings.
        config: The resolved experiment configuration (plain dict), stored in every checkpoint.
        freeze_sensor: Keep ``model.sensor_encoder`` fixed and cache its BEV per frame.
        sensor_cache_frames: Capacity of that cache.
        diagnostics_every: Log the per-term gradient norms at the first logged step after every this
            many steps (0: never); the cheap diagnostics (mode agreement, sigmas, mode entropy) at
            every logged step (``train.log_every_n_steps``).
    """

    def __init__(
        self,
        model: nn.Module,
        optim: OptimConfig,
        config: dict[str, Any] | None = None,
        *,
        freeze_sensor: bool = False,
        sensor_cache_frames: int = 4096,
        diagnostics_every: int = 0,
    ) -> None:
        super().__init__()
        loss = getattr(model, "loss", None)
        if not callable(loss):
            raise TypeError(f"{type(model).__name__} has no loss(pred, batch) method")
        self._loss: Callable[[Prediction, Batch], dict[str, torch.Tensor]] = loss
        self.model = model
        self.optim = optim
        self.config = dict(config or {})
        self.schedule: WarmupCosine | None = None
        self.diagnostics_every = diagnostics_every
        self._last_gradient_norms: int | None = None  # step of the last per-term gradient norms
        self.bev_cache: FrozenBEVCache | None = None
        # A child module, so Lightning moves its states to the device; not in the state_dict.
        self.val_metrics = PaperMetrics()
        self._frozen: nn.Module | None = None
        if freeze_sensor:
            encoder = getattr(model, "sensor_encoder", None)
            if not isinstance(encoder, nn.Module):
                raise ValueError("freeze_sensor needs a model with a sensor_encoder")
            encoder.requires_grad_(False)
            encoder.eval()
            self._frozen = encoder
            self.bev_cache = FrozenBEVCache(sensor_cache_frames)

    @property
    def frozen_encoder(self) -> nn.Module | None:
        """The frozen sensor encoder (None when not frozen)."""
        return self._frozen

    @property
    def frozen_modules(self) -> int:
        """How many modules the frozen sensor encoder holds, itself included (0 when not frozen)."""
        return 0 if self._frozen is None else sum(1 for _ in self._frozen.modules())

    def forward(self, batch: Batch) -> Prediction:
        if self.bev_cache is None or self._frozen is None:
            return self.model(batch)
        return self.model(batch, bev=self.bev_cache.bev(self._frozen, batch))

    def train(self, mode: bool = True) -> BEVTrajModule:
        super().train(mode)
        if self._frozen is not None:  # frozen: BatchNorm statistics and augmentation stay off
            self._frozen.eval()
        return self

    # ------------------------------------------------------------------ optimisation

    def configure_optimizers(self) -> torch.optim.Optimizer:
        # The rate is set before every step by on_train_batch_start; the schedule itself is built
        # in on_train_start, once the loader length is known. (Asking for the length here would
        # set the train loader up before a resumed run restores its position.)
        return adamw(
            (p for p in self.model.parameters() if p.requires_grad),
            lr=self.optim.lr,
            betas=(self.optim.beta1, self.optim.beta2),
            weight_decay=self.optim.weight_decay,
            allow_fused=not mixed_precision(self),
        )

    def on_train_start(self) -> None:
        trainer = self.trainer
        batches = trainer.num_training_batches
        if not math.isfinite(batches):
            raise ValueError("the training loader has no length; the LR schedule needs steps per epoch")
        steps_per_epoch = max(1, math.ceil(batches / trainer.accumulate_grad_batches))
        self.schedule = self.optim.schedule(steps_per_epoch)

    def on_train_batch_start(self, batch: Batch, batch_idx: int) -> None:
        # The rate is a function of the optimizer step only, so a resumed run (mid-epoch
        # included) continues on exactly the same curve.
        if self.schedule is None:
            raise RuntimeError("configure_optimizers was not called before training")
        lr = self.schedule(int(self.trainer.global_step))
        for optimizer in self.trainer.optimizers:
            for group in optimizer.param_groups:
                group["lr"] = lr

    def training_step(self, batch: Batch, batch_idx: int) -> torch.Tensor:
        pred = self(batch)
        losses = self._loss(pred, batch)
        total = losses["total"]
        if not torch.isfinite(total):
            raise FloatingPointError(f"training loss is {total.item()} at step {self.global_step}")
        if self._logs_this_step():  # Lightning writes step metrics only then: skip the cost otherwise
            b = batch.batch_size
            self.log("train/loss", total, prog_bar=True, batch_size=b)
            for name, value in losses.items():
                if name != "total":
                    self.log(f"train/{name}", value.detach(), batch_size=b)
            self.log("train/lr", self.trainer.optimizers[0].param_groups[0]["lr"], batch_size=b)
            self._log_diagnostics(pred, batch, losses)
        return total

    def _logs_this_step(self) -> bool:
        """Whether Lightning writes this training step's metrics (every ``train.log_every_n_steps``).

        Lightning's own rule from public trainer state: it writes after optimizer step n when
        ``n % log_every_n_steps == 0`` (n counted from 1) and at the last step; during
        ``training_step`` ``global_step`` still counts the steps before this one.
        """
        trainer = self.trainer
        # The Trainer argument; Lightning sets the attribute at init (untyped, hence getattr).
        every = int(getattr(trainer, "log_every_n_steps", 1))
        if every <= 0:
            return False
        return (int(trainer.global_step) + 1) % every == 0 or bool(trainer.should_stop)

    def _log_diagnostics(self, pred: Prediction, batch: Batch, losses: dict[str, torch.Tensor]) -> None:
        b = batch.batch_size
        cheap = {**mode_agreement(pred, batch), **sigma_statistics(pred, batch)}
        cheap["mode_entropy"] = mode_entropy(pred.probs)
        cheap["goal_response"] = goal_response(pred, batch)
        cheap["modes_behind"] = modes_behind(pred)
        for name, value in cheap.items():
            if math.isfinite(value):
                self.log(f"diag/{name}", value, batch_size=b)
        every, step, last = self.diagnostics_every, int(self.global_step), self._last_gradient_norms
        if every > 0 and (last is None or step - last >= every):
            self._last_gradient_norms = step
            norms = loss_gradient_norms(losses, self.model.parameters())
            for name, value in norms.items():
                self.log(f"diag/grad_{name}", value, batch_size=b)

    # ------------------------------------------------------------------ validation

    def validation_step(self, batch: Batch, batch_idx: int) -> None:
        pred = self(batch)
        losses = self._loss(pred, batch)
        self.log("val/loss", losses["total"], sync_dist=True, batch_size=batch.batch_size)
        self.val_metrics.update(pred, batch)

    def on_validation_epoch_end(self) -> None:
        # compute() sums the states over all processes, so every rank logs the same exact means:
        # no further reduction (sync_dist) is wanted. Nothing is logged when no target was scored.
        for name, value in self.val_metrics.compute().items():
            self.log(f"val/{name}", value, prog_bar=name == "minFDE10")
        self.val_metrics.reset()

    # ------------------------------------------------------------------ checkpoints

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[CONFIG_KEY] = self.config
        checkpoint[FORMAT_KEY] = FORMAT_VERSION


def build_model(cfg: ExperimentConfig) -> nn.Module:
    """The model of ``cfg.architecture``: BEVTraj of ``cfg.model`` with the sensor encoder of
    ``cfg.sensor`` (none when use_bev is off), the MLP baseline of ``cfg.mlp`` or the HD-map
    baseline of ``cfg.hdmap``."""
    from bevtraj.baselines.hdmap import HDMapBaseline
    from bevtraj.baselines.mlp import MLPBaseline
    from bevtraj.model.bevtraj import BEVTraj
    from bevtraj.model.sensor_encoder import build_sensor_encoder

    if cfg.architecture == "mlp":
        return MLPBaseline(cfg.mlp, cfg.model.num_modes, cfg.model.top_mode)
    if cfg.architecture == "hdmap":
        return HDMapBaseline(cfg.hdmap, cfg.model.num_modes, cfg.model.top_mode)
    sensor_encoder = build_sensor_encoder(cfg.sensor) if cfg.model.use_bev else None
    return BEVTraj(cfg.model, sensor_encoder)
