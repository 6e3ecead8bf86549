"""Every frame a frozen-sensor run reads, encoded before its first step (``train.freeze_sensor``).

With the sensor encoder frozen, its BEV is a pure function of the sensor frame
(:mod:`bevtraj.train.bev_cache`). When the cache can hold every frame of the train and val windows,
:func:`bevtraj.train.trainer.fit` builds the data without sensor inputs and this callback, at fit
start, reads each frame's sensors once through a sensor-loading view of each dataset
(:meth:`WindowDataset.with_sensors`) and encodes it into the cache; then no training or validation
batch carries LiDAR points or images (their collation was a tenth of a demo step), and a frame the
cache lacks is an error, not an encoding.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import Callback
from torch.utils.data import Dataset, Subset

from bevtraj.data.collate import collate_samples
from bevtraj.data.dataset import FrameKey, WindowDataset
from bevtraj.progress import progress as progress_bar
from bevtraj.train.datamodule import BEVTrajDataModule, first_window_of_each_frame

if TYPE_CHECKING:
    from bevtraj.train.config import ExperimentConfig

SPLITS = ("train", "val")


def _frames(dataset: Dataset[Any]) -> dict[FrameKey, int]:
    """The first index of every sensor frame of a WindowDataset (or a Subset of one)."""
    first = first_window_of_each_frame(dataset)
    if first is None:
        raise TypeError(f"a frozen-BEV prefill needs WindowDatasets, got {type(dataset).__name__}")
    return first


def _with_sensors(dataset: Dataset[Any]) -> Dataset[Any]:
    """``dataset`` (a WindowDataset or a Subset of one) with sensor inputs, index for index."""
    if isinstance(dataset, Subset):
        return Subset(_with_sensors(dataset.dataset), dataset.indices)
    if not isinstance(dataset, WindowDataset):
        raise TypeError(f"a frozen-BEV prefill needs WindowDatasets, got {type(dataset).__name__}")
    return dataset.with_sensors()


def frames_needed(datamodule: BEVTrajDataModule) -> int:
    """Distinct sensor frames of the data module's train and val windows (indexes both splits)."""
    keys: set[FrameKey] = set()
    for split in SPLITS:
        keys.update(_frames(datamodule.dataset(split)))
    return len(keys)


class FrozenBEVPrefill(Callback):
    """At fit start, encode every frame of the train and val windows into the module's BEV cache.

    Args:
        cfg: The experiment configuration (its ``train.progress_bar``).
        batch_size: Frames encoded per encoder call.
    """

    def __init__(self, cfg: ExperimentConfig, batch_size: int = 16) -> None:
        self.cfg = cfg
        self.batch_size = batch_size

    def on_fit_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        cache = getattr(pl_module, "bev_cache", None)
        encoder = getattr(pl_module, "frozen_encoder", None)
        datamodule = getattr(trainer, "datamodule", None)
        if cache is None or encoder is None or not isinstance(datamodule, BEVTrajDataModule):
            raise ValueError("FrozenBEVPrefill needs a frozen-sensor BEVTrajModule and a BEVTrajDataModule")
        todo: list[tuple[Dataset[Any], int]] = []
        for split in SPLITS:
            used = datamodule.dataset(split)
            sensors = _with_sensors(used)
            todo += [(sensors, index) for key, index in _frames(used).items() if key not in cache]
        if len(todo) > cache.capacity:
            raise ValueError(
                f"FrozenBEVPrefill: {len(todo)} frames do not fit train.sensor_cache_frames={cache.capacity}"
            )
        chunks = range(0, len(todo), self.batch_size)
        bar = progress_bar(
            chunks, desc="encoding the frozen BEV", unit="batch", enabled=self.cfg.train.progress_bar
        )
        with torch.no_grad():
            for start in bar:
                batch = collate_samples([ds[i] for ds, i in todo[start : start + self.batch_size]])
                cache.bev(encoder, batch.to(pl_module.device))
        cache.sealed = True
