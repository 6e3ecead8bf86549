"""Pre-training of the sensor encoder on BEV map segmentation (paper Sec. IV-B), on the Lightning loop.

The encoder (any mode) plus :class:`~bevtraj.model.sensor_encoder.seg_head.BEVSegHead` are trained
against ``Batch.bev_labels`` (per-class sigmoid), with AdamW, linear warm-up then cosine decay,
gradient clipping, and per-class IoU on a validation set after every epoch. The checkpoint is a plain
dict (loadable with ``torch.load(weights_only=True)``):

  ``format``: ``"bevtraj-sensor-pretrain-v1"``; ``encoder_config``: the SensorEncoderConfig as a dict;
  ``sensor_encoder`` / ``seg_head``: state dicts; ``head_channels``; ``recipe``: the other
  PretrainConfig fields (loss, learning rates, seed, ...); ``epoch``; ``history``: per-epoch loss and IoU.

:func:`load_pretrained_encoder` rebuilds the encoder from it (the main training loads those weights).
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Iterator, Sized
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.pytorch.callbacks import TQDMProgressBar
from omegaconf import OmegaConf
from torch import nn
from torch.utils.data import DataLoader, Dataset, Subset

from bevtraj.data.schema import Batch, DataError
from bevtraj.model.sensor_encoder import SensorEncoder, SensorEncoderConfig, build_sensor_encoder
from bevtraj.model.sensor_encoder.config import sensor_encoder_preset
from bevtraj.model.sensor_encoder.seg_head import BEVSegHead, labels_to_grid
from bevtraj.train.checkpoint import atomic_write_bytes
from bevtraj.train.datamodule import first_window_of_each_frame
from bevtraj.train.lightning_quiet import quiet_lightning
from bevtraj.train.segmentation_module import EpochHook, SegmentationModule, bev_labels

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


@dataclass
class PretrainResult:
    """What :func:`pretrain` did: per-epoch history (train loss, validation IoU) and the model."""

    model: SegmentationModel
    history: list[dict[str, float]]
    checkpoint: Path | None


def _trainer_devices(device: torch.device | str) -> tuple[str, int | list[int]]:
    """Lightning's (accelerator, devices) for a torch device string such as ``cpu`` or ``cuda:1``."""
    dev = torch.device(device)
    if dev.type == "cuda":
        return "gpu", [dev.index or 0]
    return dev.type, 1


class _Batches:
    """One re-iterable of batches for Lightning, which would take a plain list for several loaders."""

    def __init__(self, batches: Iterable[Batch]) -> None:
        self.batches = batches

    def __iter__(self) -> Iterator[Batch]:
        return iter(self.batches)

    def __len__(self) -> int:
        if not isinstance(self.batches, Sized):
            raise TypeError("the batches have no length")
        return len(self.batches)


def _loader(batches: Iterable[Batch]) -> Iterable[Batch]:
    return batches if isinstance(batches, DataLoader) else _Batches(batches)


def pretrain(
    cfg: PretrainConfig,
    train_batches: Iterable[Batch],
    val_batches: Iterable[Batch],
    out: str | Path | None = None,
    device: torch.device | str = "cpu",
    progress: bool = True,
    on_epoch: EpochHook | None = None,
) -> PretrainResult:
    """Train encoder + head on BEV segmentation with Lightning; IoU per class after each epoch.

    Args:
        cfg: Settings.
        train_batches: Re-iterable training batches (e.g. a DataLoader) with ``bev_labels``.
        val_batches: Re-iterable validation batches.
        out: Checkpoint path (written atomically after every epoch), or None.
        device: Torch device.
        progress: Show Lightning's progress bar.
        on_epoch: Called with (epoch, metrics) after each epoch (after the checkpoint is written).

    Returns:
        The trained model (in eval mode), the history and the checkpoint path.
    """
    if cfg.epochs < 1:
        raise ValueError(f"pretrain: epochs must be >= 1, got {cfg.epochs}")
    for name, batches in (("training", train_batches), ("validation", val_batches)):
        if isinstance(batches, Sized) and len(batches) == 0:
            raise DataError(f"pretrain: the {name} set is empty")
    pl.seed_everything(cfg.seed, verbose=False)
    model = build_segmentation_model(cfg)
    path = Path(out) if out is not None else None

    def after_epoch(epoch: int, metrics: dict[str, float]) -> None:
        if path is not None:
            save_checkpoint(path, model, cfg, epoch, module.history)
        if on_epoch is not None:
            on_epoch(epoch, metrics)

    module = SegmentationModule(model, cfg, after_epoch)
    accelerator, devices = _trainer_devices(device)
    quiet_lightning()
    trainer = pl.Trainer(
        accelerator=accelerator,
        devices=devices,
        max_epochs=cfg.epochs,
        gradient_clip_val=cfg.grad_clip or None,
        gradient_clip_algorithm="norm",
        num_sanity_val_steps=0,
        logger=False,
        enable_checkpointing=False,
        enable_model_summary=False,
        enable_progress_bar=progress,
        callbacks=[TQDMProgressBar(refresh_rate=1)] if progress else [],
        use_distributed_sampler=False,
    )
    trainer.fit(module, train_dataloaders=_loader(train_batches), val_dataloaders=_loader(val_batches))
    if len(module.history) < cfg.epochs:
        raise DataError(f"pretrain: {len(module.history)} of {cfg.epochs} epochs validated (empty batches?)")
    model.eval()
    return PretrainResult(model=model, history=module.history, checkpoint=path)


def save_checkpoint(
    path: Path, model: SegmentationModel, cfg: PretrainConfig, epoch: int, history: list[dict[str, float]]
) -> None:
    """Write the checkpoint (see the module docstring) atomically."""
    state = {
        "format": CHECKPOINT_FORMAT,
        "encoder_config": OmegaConf.to_container(OmegaConf.structured(cfg.encoder)),
        "sensor_encoder": model.encoder.state_dict(),
        "seg_head": model.head.state_dict(),
        "head_channels": cfg.head_channels,
        "recipe": {f.name: getattr(cfg, f.name) for f in fields(cfg) if f.name != "encoder"},
        "epoch": epoch,
        "history": history,
    }
    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write_bytes(path, buffer.getvalue())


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
    first = first_window_of_each_frame(dataset)
    return dataset if first is None else Subset(dataset, list(first.values()))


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
    cache_size: int = 8,
) -> DataLoader[Any]:
    """A DataLoader of one sample per sensor frame of ``split`` (``WindowDataset`` + ``collate_samples``).

    ``source_options`` go to the source's constructor (e.g. ``{"config": "tiny"}`` for ``sim``).
    Frames without a BEV label raster or without the sensors an encoder of ``mode`` reads are
    selected out with a warning (the split is refused when none is left). ``progress`` shows a bar
    while the split is indexed. ``cache_size`` scenes stay decoded in memory: a shuffled epoch
    visits every scene many times, so a cache that holds the split decodes each scene once.
    """
    from bevtraj.data.collate import collate_samples
    from bevtraj.data.dataset import WindowDataset
    from bevtraj.data.inputs import BEV_LABELS, encoder_inputs
    from bevtraj.data.sources.base import make_source

    src = make_source(source, root, **(source_options or {}))
    src.check_split(split)
    require = encoder_inputs(mode) | {BEV_LABELS}
    windows = WindowDataset(
        src, split, sensors=True, progress=progress, require=require, cache_size=cache_size
    )
    frames = unique_frames(windows)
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
    labels = labels_to_grid(bev_labels(batch), logits.shape[-1])[0].cpu().numpy()
    return labels, probs
