"""Pre-training of the sensor encoder on BEV map segmentation (paper Sec. IV-B), a plain torch loop.

The encoder (any mode) plus :class:`~bevtraj.model.sensor_encoder.seg_head.BEVSegHead` are trained
against ``Batch.bev_labels`` (per-class sigmoid), with AdamW, linear warm-up then cosine decay,
gradient clipping, and per-class IoU on a validation set after every epoch. The checkpoint is a plain
dict (loadable with ``torch.load(weights_only=True)``):

  ``format``: ``"bevtraj-sensor-pretrain-v1"``; ``encoder_config``: the SensorEncoderConfig as a dict;
  ``sensor_encoder`` / ``seg_head``: state dicts; ``epoch``; ``history``: per-epoch loss and IoU.

:func:`load_pretrained_encoder` rebuilds the encoder from it (the main training loads those weights).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterable, Sized
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from torch import nn
from torch.utils.data import DataLoader, Dataset, Subset

from bevtraj.data.schema import Batch, DataError
from bevtraj.model.sensor_encoder import SensorEncoder, SensorEncoderConfig, build_sensor_encoder
from bevtraj.model.sensor_encoder.config import sensor_encoder_preset
from bevtraj.model.sensor_encoder.seg_head import (
    CLASS_NAMES,
    BEVSegHead,
    iou_counts,
    iou_from_counts,
    labels_to_grid,
)
from bevtraj.progress import progress as progress_bar

CHECKPOINT_FORMAT = "bevtraj-sensor-pretrain-v1"


@dataclass
class PretrainConfig:
    """Pre-training settings.

    Attributes:
        encoder: The sensor encoder to pre-train.
        epochs: Passes over the training frames.
        lr: Peak learning rate (AdamW).
        final_lr: Learning rate at the end of the cosine.
        weight_decay: AdamW weight decay (paper: 0.01).
        warmup_fraction: Fraction of all steps spent in the linear warm-up.
        grad_clip: Gradient-norm clip (0 = off).
        head_channels: Width of the segmentation head.
        loss: ``"focal"`` or ``"bce"``.
        threshold: Probability threshold of the IoU.
        seed: Seed of torch, numpy and random.
    """

    encoder: SensorEncoderConfig = field(default_factory=lambda: sensor_encoder_preset("tiny"))
    epochs: int = 1
    lr: float = 1e-3
    final_lr: float = 1e-5
    weight_decay: float = 0.01
    warmup_fraction: float = 0.05
    grad_clip: float = 35.0
    head_channels: int = 64
    loss: str = "focal"
    threshold: float = 0.5
    seed: int = 0


class SegmentationModel(nn.Module):
    """Sensor encoder + BEV segmentation head: Batch -> logits (B, len(BEVClass), H, W)."""

    def __init__(self, encoder: SensorEncoder, head: BEVSegHead) -> None:
        super().__init__()
        self.encoder = encoder
        self.head = head

    def forward(self, batch: Batch) -> torch.Tensor:
        return self.head(self.encoder(batch))


def build_segmentation_model(cfg: PretrainConfig) -> SegmentationModel:
    encoder = build_sensor_encoder(cfg.encoder)
    return SegmentationModel(encoder, BEVSegHead(encoder.out_channels, cfg.head_channels, loss=cfg.loss))


def warmup_cosine(step: int, total: int, warmup: int, peak: float, final: float) -> float:
    """Rate at optimizer step ``step``: linear warm-up to ``peak``, cosine to ``final`` at ``total``."""
    if step < warmup:
        return peak * (step + 1) / warmup
    if step >= total:
        return final
    progress = (step - warmup) / max(1, total - warmup)
    return final + 0.5 * (peak - final) * (1.0 + math.cos(math.pi * progress))


def _labels(batch: Batch) -> torch.Tensor:
    if batch.bev_labels is None:
        raise DataError(
            f"pretraining needs BEV labels but batch {batch.sample_ids[:2]} has none "
            "(the source must provide Scene.bev_labels)"
        )
    return batch.bev_labels


@torch.no_grad()
def evaluate(
    model: SegmentationModel,
    batches: Iterable[Batch],
    device: torch.device | str = "cpu",
    threshold: float = 0.5,
    progress: bool = False,
) -> dict[str, float]:
    """Per-class IoU (keys ``CLASS_NAMES``), their mean (``mean_iou``, NaN classes skipped) and ``loss``."""
    model.eval()
    inter = union = None
    losses: list[float] = []
    for batch in progress_bar(batches, desc="eval", unit="batch", enabled=progress, leave=False):
        batch = batch.to(device)
        logits = model(batch)
        labels = labels_to_grid(_labels(batch), logits.shape[-1])
        losses.append(float(model.head.loss(logits, labels)))
        i, u = iou_counts(torch.sigmoid(logits), labels, threshold)
        inter = i if inter is None else inter + i
        union = u if union is None else union + u
    if inter is None or union is None:
        raise DataError("evaluate: the validation set is empty")
    ious = iou_from_counts(inter, union)
    out = {name: v for name, v in zip(CLASS_NAMES, ious, strict=True)}
    seen = [v for v in ious if not math.isnan(v)]
    out["mean_iou"] = float(np.mean(seen)) if seen else float("nan")
    out["loss"] = float(np.mean(losses))
    return out


@dataclass
class PretrainResult:
    """What :func:`pretrain` did: per-epoch history (train loss, validation IoU) and the model."""

    model: SegmentationModel
    history: list[dict[str, float]]
    checkpoint: Path | None


def pretrain(
    cfg: PretrainConfig,
    train_batches: Iterable[Batch],
    val_batches: Iterable[Batch],
    out: str | Path | None = None,
    device: torch.device | str = "cpu",
    progress: bool = True,
    on_epoch: Callable[[int, dict[str, float]], None] | None = None,
) -> PretrainResult:
    """Train encoder + head on BEV segmentation; evaluate IoU per class after each epoch.

    Args:
        cfg: Settings.
        train_batches: Re-iterable training batches (e.g. a DataLoader) with ``bev_labels``.
        val_batches: Re-iterable validation batches.
        out: Checkpoint path (written after every epoch), or None.
        device: Torch device.
        progress: Show tqdm bars.
        on_epoch: Called with (epoch, metrics) after each epoch.

    Returns:
        The trained model, the history and the checkpoint path.
    """
    if cfg.epochs < 1:
        raise ValueError(f"pretrain: epochs must be >= 1, got {cfg.epochs}")
    seed_everything(cfg.seed)
    model = build_segmentation_model(cfg).to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps_per_epoch = len(train_batches) if isinstance(train_batches, Sized) else None
    total = cfg.epochs * steps_per_epoch if steps_per_epoch else 0
    warmup = round(cfg.warmup_fraction * total)
    history: list[dict[str, float]] = []
    path = Path(out) if out is not None else None
    step = 0
    for epoch in range(cfg.epochs):
        model.train()
        losses: list[float] = []
        bar = progress_bar(
            train_batches,
            desc=f"pretrain epoch {epoch + 1}/{cfg.epochs}",
            unit="batch",
            enabled=progress,
            total=steps_per_epoch,
        )
        for batch in bar:
            lr = warmup_cosine(step, total, warmup, cfg.lr, cfg.final_lr) if total else cfg.lr
            for group in optimizer.param_groups:
                group["lr"] = lr
            batch = batch.to(device)
            logits = model(batch)
            loss = model.head.loss(logits, _labels(batch))
            if not torch.isfinite(loss):
                raise FloatingPointError(
                    f"pretrain: non-finite loss at step {step} (batch {batch.sample_ids[:2]})"
                )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            optimizer.step()
            step += 1
            losses.append(float(loss.detach()))
            bar.set_postfix(loss=f"{losses[-1]:.4f}", lr=f"{lr:.1e}")
        if not losses:
            raise DataError("pretrain: the training set is empty")
        metrics = {"epoch": float(epoch + 1), "train_loss": float(np.mean(losses))}
        metrics.update(
            {f"val_{k}": v for k, v in evaluate(model, val_batches, device, cfg.threshold).items()}
        )
        history.append(metrics)
        if path is not None:
            save_checkpoint(path, model, cfg, epoch + 1, history)
        if on_epoch is not None:
            on_epoch(epoch + 1, metrics)
    return PretrainResult(model=model, history=history, checkpoint=path)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)  # noqa: NPY002 - seeds code that uses the legacy global generator
    torch.manual_seed(seed)


def save_checkpoint(
    path: Path, model: SegmentationModel, cfg: PretrainConfig, epoch: int, history: list[dict[str, float]]
) -> None:
    """Write the checkpoint (see the module docstring) atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "format": CHECKPOINT_FORMAT,
        "encoder_config": OmegaConf.to_container(OmegaConf.structured(cfg.encoder)),
        "sensor_encoder": model.encoder.state_dict(),
        "seg_head": model.head.state_dict(),
        "head_channels": cfg.head_channels,
        "epoch": epoch,
        "history": history,
    }
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def read_pretrain_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load and check a pre-training checkpoint (weights only, no code runs)."""
    from bevtraj.train.checkpoint import load_file

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such pre-training checkpoint: {path}")
    state = load_file(path)
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise DataError(f"{path}: not a sensor-encoder pre-training checkpoint (format {CHECKPOINT_FORMAT})")
    return state


def load_pretrained_encoder(path: str | Path, mode: str | None = None) -> SensorEncoder:
    """Rebuild the pre-trained :class:`SensorEncoder` from a checkpoint (optionally another mode's subset).

    Args:
        path: Checkpoint written by :func:`pretrain`.
        mode: Build this mode instead of the stored one; only the weights it has are loaded
            (e.g. the LiDAR branch of a fused checkpoint), and it must find all of them.
    """
    state = read_pretrain_checkpoint(path)
    cfg_dict = dict(state["encoder_config"])
    if mode is not None:
        cfg_dict["mode"] = mode
    encoder = build_sensor_encoder(cfg_dict)
    weights = state["sensor_encoder"]
    if mode is None or mode == state["encoder_config"]["mode"]:
        encoder.load_state_dict(weights, strict=True)
        return encoder
    own = encoder.state_dict()
    shared = {k: v for k, v in weights.items() if k in own and v.shape == own[k].shape}
    missing = encoder.load_state_dict(shared, strict=False).missing_keys
    prefixes = ("fuser.",)  # the fuser's input width depends on the mode
    lacking = [k for k in missing if not k.startswith(prefixes)]
    if lacking:
        raise DataError(
            f"{path}: checkpoint lacks {len(lacking)} weights of mode {mode!r} (e.g. {lacking[:3]})"
        )
    return encoder


INIT_IGNORED_KEYS: tuple[str, ...] = ("augment", "pretrained_path")
"""Encoder-config fields that may differ between pre-training and the run it initialises."""


def init_encoder_from_pretrain(encoder: nn.Module, path: str | Path, expected: SensorEncoderConfig) -> None:
    """Load a pre-training checkpoint's encoder weights into ``encoder`` (built from ``expected``).

    The paper initialises its sensor encoder from a BEV map-segmentation checkpoint; this is that
    step for ``bevtraj pretrain`` checkpoints.

    Raises:
        DataError: The file is not a pre-training checkpoint, or it was made with another encoder
            configuration (the message names the differing keys; augmentation may differ).
    """
    state = read_pretrain_checkpoint(path)
    stored = {k: v for k, v in dict(state["encoder_config"]).items() if k not in INIT_IGNORED_KEYS}
    wanted_any = OmegaConf.to_container(OmegaConf.structured(expected))
    assert isinstance(wanted_any, dict)
    wanted = {k: v for k, v in wanted_any.items() if k not in INIT_IGNORED_KEYS}
    differing = sorted(str(k) for k in set(stored) | set(wanted) if stored.get(k) != wanted.get(k))
    if differing:
        raise DataError(
            f"{path}: pre-trained with another sensor-encoder config (differs in: {', '.join(differing)})"
        )
    encoder.load_state_dict(state["sensor_encoder"], strict=True)


def unique_frames(dataset: Dataset[Any]) -> Dataset[Any]:
    """One window per (scene, time) of a ``WindowDataset``: windows of other targets share the sensors."""
    windows = getattr(dataset, "windows", None)
    if windows is None:
        return dataset
    seen: set[tuple[str, int]] = set()
    keep: list[int] = []
    for i, w in enumerate(windows):
        key = (w.scene, int(w.time_index))
        if key not in seen:
            seen.add(key)
            keep.append(i)
    return Subset(dataset, keep)


def frame_loader(
    source: str,
    root: str | Path | None,
    split: str,
    batch_size: int,
    shuffle: bool,
    max_frames: int | None = None,
    num_workers: int = 0,
    seed: int = 0,
    source_options: dict[str, Any] | None = None,
    mode: str = "fused",
    progress: bool = True,
) -> DataLoader[Any]:
    """A DataLoader of one sample per sensor frame of ``split`` (``WindowDataset`` + ``collate_samples``).

    ``source_options`` go to the source's constructor (e.g. ``{"config": "tiny"}`` for ``sim``).
    Frames without a BEV label raster or without the sensors an encoder of ``mode`` reads are
    selected out with a warning (the split is refused when none is left). ``progress`` shows a bar
    while the split is indexed.
    """
    from bevtraj.data.collate import collate_samples
    from bevtraj.data.dataset import WindowDataset
    from bevtraj.data.inputs import BEV_LABELS, encoder_inputs
    from bevtraj.data.sources.base import make_source

    src = make_source(source, root, **(source_options or {}))
    src.check_split(split)
    require = encoder_inputs(mode) | {BEV_LABELS}
    frames = unique_frames(WindowDataset(src, split, sensors=True, progress=progress, require=require))
    if len(frames) == 0:  # type: ignore[arg-type]
        raise DataError(f"source {source!r} split {split!r} has no windows")
    if max_frames is not None and len(frames) > max_frames:  # type: ignore[arg-type]
        rng = np.random.default_rng(seed)
        idx = np.sort(rng.choice(len(frames), size=max_frames, replace=False))  # type: ignore[arg-type]
        frames = Subset(frames, idx.tolist())
    generator = torch.Generator().manual_seed(seed)
    return DataLoader(
        frames,
        batch_size=batch_size,
        shuffle=shuffle,
        collate_fn=collate_samples,
        num_workers=num_workers,
        generator=generator,
    )


@torch.no_grad()
def predict_first_sample(model: SegmentationModel, batch: Batch) -> tuple[np.ndarray, np.ndarray]:
    """The label raster and the predicted probabilities of the batch's first sample, each (C, H, W)
    on the model's grid, with the model put in eval mode (:func:`bevtraj.viz.pretrain.plot_prediction`
    draws them)."""
    model.eval()
    logits = model(batch)
    probs = torch.sigmoid(logits[0]).cpu().numpy()
    labels = labels_to_grid(_labels(batch), logits.shape[-1])[0].cpu().numpy()
    return labels, probs
