"""Every frame a frozen-sensor run reads, encoded before its first step (``train.freeze_sensor``).

With the sensor encoder frozen, its BEV is a pure function of the sensor frame
(:mod:`bevtraj.train.bev_cache`). When the cache can hold every frame of the train and val windows,
:func:`bevtraj.train.trainer.fit` builds the data without sensor inputs and this callback, at fit
start, reads each frame's sensors once from a sensor-loading twin of each dataset and encodes it
into the cache; then no training or validation batch carries LiDAR points or images (their
collation was a tenth of a demo step), and a frame the cache lacks is an error, not an encoding.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import Callback
from torch.utils.data import Dataset, Subset

from bevtraj.data.collate import collate_samples
from bevtraj.data.dataset import WindowDataset
from bevtraj.data.sources.base import make_source
from bevtraj.progress import progress as progress_bar
from bevtraj.train.bev_cache import FrameKey

if TYPE_CHECKING:
    from bevtraj.train.config import ExperimentConfig
    from bevtraj.train.datamodule import BEVTrajDataModule

SPLITS = ("train", "val")


def _windows(dataset: Dataset[Any]) -> tuple[WindowDataset, list[int]]:
    """The WindowDataset under ``dataset`` (a Subset of one, or one) and the rows it uses."""
    if isinstance(dataset, Subset):
        base, rows = _windows(dataset.dataset)
        return base, [rows[i] for i in dataset.indices]
    if not isinstance(dataset, WindowDataset):
        raise TypeError(f"a frozen-BEV prefill needs WindowDatasets, got {type(dataset).__name__}")
    return dataset, list(range(len(dataset)))


def frame_rows(dataset: Dataset[Any]) -> dict[FrameKey, int]:
    """One row of the underlying WindowDataset per distinct (scene, time) frame ``dataset`` reads."""
    base, rows = _windows(dataset)
    frames: dict[FrameKey, int] = {}
    for row in rows:
        window = base.windows[row]
        frames.setdefault((window.scene, int(window.time_index)), row)
    return frames


def frames_needed(datamodule: BEVTrajDataModule) -> int:
    """Distinct sensor frames of the data module's train and val windows (indexes both splits)."""
    keys: set[FrameKey] = set()
    for split in SPLITS:
        keys.update(frame_rows(datamodule.dataset(split)))
    return len(keys)


class FrozenBEVPrefill(Callback):
    """At fit start, encode every frame of the train and val windows into the module's BEV cache.

    Args:
        cfg: The experiment configuration (its data section builds the sensor-loading twins).
        batch_size: Frames encoded per encoder call.
    """

    def __init__(self, cfg: ExperimentConfig, batch_size: int = 16) -> None:
        self.cfg = cfg
        self.batch_size = batch_size

    def on_fit_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        from bevtraj.train.datamodule import BEVTrajDataModule, window_dataset

        cache = getattr(pl_module, "bev_cache", None)
        encoder = getattr(pl_module, "frozen_encoder", None)
        datamodule = getattr(trainer, "datamodule", None)
        if cache is None or encoder is None or not isinstance(datamodule, BEVTrajDataModule):
            raise ValueError("FrozenBEVPrefill needs a frozen-sensor BEVTrajModule and a BEVTrajDataModule")
        data = self.cfg.data
        source = make_source(data.source, root=data.root, **dict(data.options))
        names = {"train": data.train_split, "val": data.val_split}
        todo: list[tuple[WindowDataset, int]] = []
        for split in SPLITS:
            used = datamodule.dataset(split)
            twin = window_dataset(self.cfg, source, names[split], sensors=True, memoize=False)
            if twin.windows != _windows(used)[0].windows:
                raise RuntimeError(f"the sensor-loading {split} twin lists other windows")
            todo += [(twin, row) for key, row in frame_rows(used).items() if key not in cache]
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
                batch = collate_samples([ds[row] for ds, row in todo[start : start + self.batch_size]])
                cache.bev(encoder, batch.to(pl_module.device))
        cache.sealed = True
