"""A frozen encoder's BEV encoded before training: batches without sensors, the same maps, a fallback."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import pytest
import torch
from lightning.pytorch.callbacks import Callback

from bevtraj.data.collate import collate_samples
from bevtraj.data.sources.base import make_source
from bevtraj.train.bev_cache import FrozenBEVCache
from bevtraj.train.config import load_config
from bevtraj.train.datamodule import first_window_of_each_frame, window_dataset
from bevtraj.train.module import BEVTrajModule
from bevtraj.train.pretrain import PretrainConfig, build_segmentation_model, save_checkpoint
from bevtraj.train.trainer import fit


class BatchLog(Callback):
    """Whether each training / validation batch carried LiDAR points."""

    def __init__(self) -> None:
        self.lidar: list[bool] = []

    def on_train_batch_start(
        self, trainer: pl.Trainer, module: pl.LightningModule, batch: Any, i: int
    ) -> None:
        self.lidar.append(batch.lidar is not None)

    def on_validation_batch_start(
        self, trainer: pl.Trainer, module: pl.LightningModule, batch: Any, i: int, j: int = 0
    ) -> None:
        self.lidar.append(batch.lidar is not None)


def _config(tmp_path: Path, *extra: str) -> Any:
    world = [
        f"data.root={tmp_path / 'world'}",
        "data.options.num_scenes={train: 2, val: 1, test: 0}",
        "data.options.workers=1",
        "data.max_val_samples=8",
    ]
    pre = PretrainConfig(encoder=load_config("demo", world).sensor)
    torch.manual_seed(7)
    path = tmp_path / "encoder.ckpt"
    save_checkpoint(path, build_segmentation_model(pre), pre, epoch=0, history=[])
    steps = [
        "train.max_steps=3",
        "optim.schedule_steps=3",
        "optim.warmup_steps=1",
        "train.val_every_n_steps=2",
    ]
    frozen = [f"train.sensor_init={path}", "train.freeze_sensor=true"]
    run = [f"train.out_dir={tmp_path / 'runs'}", "train.progress_bar=false", *extra]
    return load_config("demo", [*world, *steps, *frozen, *run])


@pytest.mark.slow
def test_frames_are_encoded_before_training_and_batches_carry_no_sensors(tmp_path: Path) -> None:
    cfg = _config(tmp_path, "train.name=prefill")
    log = BatchLog()
    result = fit(cfg, callbacks=[log], loggers=False)
    assert log.lidar and not any(log.lidar)  # neither training nor validation read a sensor
    module = result.module
    assert isinstance(module, BEVTrajModule) and isinstance(module.bev_cache, FrozenBEVCache)
    cache, encoder = module.bev_cache, module.frozen_encoder
    assert cache.sealed and encoder is not None
    # Every frame the run read is cached, with the map the encoder computes from its sensors.
    source = make_source(cfg.data.source, root=cfg.data.root, **dict(cfg.data.options))
    twin = window_dataset(cfg, source, cfg.data.train_split, sensors=True)  # indexed on its own
    rows = first_window_of_each_frame(twin)
    assert rows is not None
    assert all(key in cache for key in rows)
    batch = collate_samples([twin[row] for row in list(rows.values())[:3]])
    with torch.no_grad():
        want = encoder(batch)
    torch.testing.assert_close(cache.bev(encoder, batch), want, rtol=1e-5, atol=1e-5)
    # A frame no prefill encoded is refused, not encoded from a batch without sensors.
    batch.scenes = ["nowhere", *batch.scenes[1:]]
    with pytest.raises(ValueError, match="not encoded before training"):
        cache.bev(encoder, batch)


@pytest.mark.slow
def test_a_cache_too_small_for_the_frames_keeps_the_sensors_in_the_batches(tmp_path: Path) -> None:
    cfg = _config(tmp_path, "train.name=small", "train.sensor_cache_frames=2")
    log = BatchLog()
    result = fit(cfg, callbacks=[log], loggers=False)
    assert log.lidar and all(log.lidar)
    cache = result.module.bev_cache
    assert isinstance(cache, FrozenBEVCache) and not cache.sealed and len(cache) <= 2
