"""Build the Lightning Trainer (callbacks, loggers, DDP) and run a training from a config.

Run folder ``<train.out_dir>/<train.name>/``::

    checkpoints/last.ckpt          latest state (refreshed at every validation, and every
                                   ``train.checkpoint_every_n_steps`` steps when set)
    checkpoints/best.ckpt          lowest val/minFDE10 so far
    checkpoints/config.yaml        the resolved configuration of the run
    tensorboard/                   TensorBoard event files
    csv/metrics.csv                the same scalars as CSV

Every checkpoint is written atomically and also embeds the resolved configuration. A resumed run
(``train.resume=last`` or a path) restores weights, optimizer, loop counters, data position and the
RNG streams, so it ends with the same weights as an uninterrupted run with the same seed.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint, TQDMProgressBar
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger
from lightning.pytorch.strategies import DDPStrategy

from bevtraj.checks import check_output_dir
from bevtraj.errors import InputError
from bevtraj.train.bev_prefill import FrozenBEVPrefill, frames_needed
from bevtraj.train.checkpoint import (
    AtomicCheckpointIO,
    CheckpointError,
    atomic_write_text,
    check_compatible,
    read_checkpoint,
)
from bevtraj.train.config import (
    CONFIG_FILE,
    ConfigError,
    ExperimentConfig,
    TrainConfig,
    parse_devices,
    parse_max_time,
    to_dict,
    to_yaml,
)
from bevtraj.train.datamodule import BEVTrajDataModule, build_datamodule
from bevtraj.train.lightning_quiet import expect_eval_modules, quiet_lightning
from bevtraj.train.module import MONITOR, BEVTrajModule, build_model

LAST = "last"
BEST = "best"


class RNGStateCallback(Callback):
    """Saves the python / numpy / torch (CPU and CUDA) RNG states in every checkpoint.

    Lightning restores weights and loops but not the random streams; without them dropout after a
    resume draws different masks. The states are applied right before the first training batch
    after the restore, so nothing that runs in between (sanity validation) can shift them.
    """

    def __init__(self) -> None:
        self._pending: dict[str, Any] | None = None

    def state_dict(self) -> dict[str, Any]:
        kind, keys, pos, has_gauss, gauss = np.random.get_state()  # noqa: NPY002 - legacy global stream
        state: dict[str, Any] = {
            "python": random.getstate(),
            "numpy": [
                kind,
                torch.from_numpy(np.asarray(keys, dtype=np.int64)),
                int(pos),
                int(has_gauss),
                float(gauss),
            ],
            "torch": torch.get_rng_state(),
        }
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._pending = dict(state_dict)

    def on_train_batch_start(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, batch: Any, batch_idx: int
    ) -> None:
        if self._pending is None:
            return
        state, self._pending = self._pending, None
        version, internal, gauss_next = state["python"]
        random.setstate((version, tuple(internal), gauss_next))
        kind, keys, pos, has_gauss, gauss = state["numpy"]
        np.random.set_state((kind, np.asarray(keys, dtype=np.uint32), pos, has_gauss, gauss))  # noqa: NPY002
        torch.set_rng_state(state["torch"])
        cuda = state.get("cuda")
        if cuda is not None and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(cuda)


class SaveConfigCallback(Callback):
    """Writes the resolved configuration beside the checkpoints when training starts (rank 0)."""

    def __init__(self, folder: Path, text: str) -> None:
        self.folder = Path(folder)
        self.text = text

    def on_fit_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if trainer.is_global_zero:
            atomic_write_text(self.folder / CONFIG_FILE, self.text)


def _is_multi_process(cfg: TrainConfig) -> bool:
    devices = parse_devices(cfg.devices)
    if cfg.num_nodes > 1 or devices == -1:
        return True
    if isinstance(devices, list):
        return len(devices) > 1
    return isinstance(devices, int) and devices > 1


def build_strategy(cfg: TrainConfig) -> tuple[Any, list[Any]]:
    """The Lightning strategy and plugins: DDP (atomic checkpoint IO inside) or ``auto``."""
    name = cfg.strategy
    if name == "auto" and _is_multi_process(cfg):
        name = "ddp"
    if name.startswith("ddp"):
        start = {"ddp": "popen", "ddp_spawn": "spawn", "ddp_notebook": "fork"}[name]
        strategy = DDPStrategy(
            start_method=start,  # type: ignore[arg-type]
            find_unused_parameters=cfg.find_unused_parameters,
            checkpoint_io=AtomicCheckpointIO(),
        )
        return strategy, []
    return "auto", [AtomicCheckpointIO()]


def build_trainer(
    cfg: ExperimentConfig, callbacks: Sequence[Callback] = (), loggers: bool = True
) -> tuple[pl.Trainer, ModelCheckpoint]:
    """A Trainer for ``cfg`` and its best-checkpoint callback.

    Args:
        cfg: The experiment configuration.
        callbacks: Extra callbacks (run before the checkpoint callbacks).
        loggers: Attach the TensorBoard and CSV loggers.

    Returns:
        The trainer and the ModelCheckpoint that tracks the best val/minFDE10.
    """
    tc = cfg.train
    ckpt_dir = cfg.checkpoint_dir()
    best = ModelCheckpoint(
        dirpath=ckpt_dir,
        filename=BEST,
        monitor=MONITOR,
        mode="min",
        save_top_k=1,
        save_last=False,
        auto_insert_metric_name=False,
        enable_version_counter=False,
    )
    # No version counter: every "last" writer refreshes the one last.ckpt (never last-v1.ckpt).
    last = ModelCheckpoint(dirpath=ckpt_dir, save_top_k=0, save_last=True, enable_version_counter=False)
    all_callbacks: list[Callback] = [
        *callbacks,
        RNGStateCallback(),
        SaveConfigCallback(ckpt_dir, to_yaml(cfg)),
    ]
    if tc.checkpoint_every_n_steps > 0:
        all_callbacks.append(
            ModelCheckpoint(
                dirpath=ckpt_dir,
                save_top_k=0,
                save_last=True,
                every_n_train_steps=tc.checkpoint_every_n_steps,
                enable_version_counter=False,
            )
        )
    all_callbacks += [best, last]
    if tc.progress_bar:
        all_callbacks.append(TQDMProgressBar(refresh_rate=1))
    logger: Any = False
    if loggers:
        run_dir = cfg.run_dir()
        logger = [
            TensorBoardLogger(save_dir=str(run_dir), name="tensorboard", version=""),
            CSVLogger(save_dir=str(run_dir), name="csv", version=""),
        ]
    strategy, plugins = build_strategy(tc)
    quiet_lightning()
    trainer = pl.Trainer(
        accelerator=tc.accelerator,
        devices=parse_devices(tc.devices),
        num_nodes=tc.num_nodes,
        strategy=strategy,
        plugins=plugins or None,
        precision=tc.precision,  # type: ignore[arg-type]
        max_epochs=tc.max_epochs,
        max_steps=tc.max_steps,
        max_time=parse_max_time(tc.max_time) if tc.max_time else None,
        gradient_clip_val=cfg.optim.grad_clip or None,
        gradient_clip_algorithm="norm",
        accumulate_grad_batches=tc.accumulate_grad_batches,
        check_val_every_n_epoch=None if tc.val_every_n_steps else tc.val_every_n_epochs,
        val_check_interval=tc.val_every_n_steps or None,
        log_every_n_steps=tc.log_every_n_steps,
        enable_progress_bar=tc.progress_bar,
        enable_model_summary=tc.progress_bar,
        deterministic=tc.deterministic,
        limit_train_batches=_limit(tc.limit_train_batches),
        limit_val_batches=_limit(tc.limit_val_batches),
        num_sanity_val_steps=tc.num_sanity_val_steps,
        sync_batchnorm=tc.sync_batchnorm and _is_multi_process(tc),
        use_distributed_sampler=False,  # the data module's ResumableSampler is already distributed
        callbacks=all_callbacks,
        logger=logger,
        default_root_dir=str(cfg.run_dir()),
    )
    return trainer, best


def _limit(value: float) -> float | int:
    return int(value) if value > 1 else float(value)


def check_run_folder(cfg: ExperimentConfig) -> None:
    """Refuse to start a fresh run over an earlier run's checkpoints (``train.resume`` / ``overwrite``).

    Also refuses a run folder that could not be created, and an accelerator this machine lacks,
    before anything is built.

    Raises:
        ConfigError: The run folder holds checkpoints and neither ``train.resume`` nor
            ``train.overwrite`` is set, or the folder / accelerator is unusable.
    """
    run_dir = cfg.run_dir()
    try:
        check_output_dir(run_dir, "train.out_dir / train.name")
    except InputError as err:
        raise ConfigError(str(err)) from None
    check_accelerator(cfg.train.accelerator)
    if cfg.train.resume is not None:
        return
    earlier = sorted(cfg.checkpoint_dir().glob("*.ckpt"))
    if not earlier:
        return
    if cfg.train.overwrite:
        for path in earlier:
            path.unlink()
        return
    raise ConfigError(
        f"run folder {run_dir} already holds an earlier run's checkpoints "
        f"({', '.join(p.name for p in earlier)}); resume it with train.resume=last, replace it with "
        "train.overwrite=true, or choose another train.name"
    )


def check_accelerator(accelerator: str) -> None:
    """Refuse ``train.accelerator`` ``gpu`` / ``cuda`` / ``mps`` on a machine without one."""
    name = str(accelerator).lower()
    if name in ("gpu", "cuda") and not torch.cuda.is_available():
        raise ConfigError(f"train.accelerator={accelerator}: CUDA is not available on this machine")
    if name == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"train.accelerator={accelerator}: MPS is not available on this machine")


def resolve_resume(cfg: ExperimentConfig) -> Path | None:
    """The checkpoint to resume from (``train.resume``), checked against ``cfg``; None = fresh start.

    Raises:
        CheckpointError: When the checkpoint is missing (explicit path), truncated, not ours, or was
            trained with a different model/sensor configuration.
    """
    resume = cfg.train.resume
    if resume is None:
        return None
    path = cfg.checkpoint_dir() / f"{LAST}.ckpt" if resume == LAST else Path(resume)
    if resume == LAST and not path.is_file():
        return None
    checkpoint = read_checkpoint(path)
    check_compatible(checkpoint, to_dict(cfg), path)
    return path


@dataclass
class FitResult:
    """What a training run produced."""

    run_dir: Path
    best_checkpoint: Path | None
    last_checkpoint: Path | None
    best_score: float | None
    global_step: int
    module: BEVTrajModule


def init_sensor_encoder(model: torch.nn.Module, cfg: ExperimentConfig) -> None:
    """Start ``model``'s sensor encoder from ``cfg.train.sensor_init`` (a pre-training checkpoint)."""
    from bevtraj.train.pretrain import init_encoder_from_pretrain

    encoder = getattr(model, "sensor_encoder", None)
    if encoder is None:
        raise ConfigError("train.sensor_init is set, but with model.use_bev off there is no sensor encoder")
    assert cfg.train.sensor_init is not None
    init_encoder_from_pretrain(encoder, cfg.train.sensor_init, cfg.sensor)


def fit(
    cfg: ExperimentConfig,
    *,
    model: torch.nn.Module | None = None,
    datamodule: BEVTrajDataModule | None = None,
    callbacks: Sequence[Callback] = (),
    loggers: bool = True,
) -> FitResult:
    """Train ``cfg`` (or resume it); checks the run folder and the resume checkpoint before anything
    is built (:func:`check_run_folder`: an earlier run is never overwritten by accident).

    Args:
        cfg: The experiment configuration.
        model: The model to train (default: built from ``cfg.model`` / ``cfg.sensor``).
        datamodule: The data (default: built from ``cfg.data``).
        callbacks: Extra Lightning callbacks.
        loggers: Attach TensorBoard and CSV loggers.

    Returns:
        Paths of the best and last checkpoints and the trained module.
    """
    check_run_folder(cfg)
    resume = resolve_resume(cfg)
    pl.seed_everything(cfg.train.seed, workers=True, verbose=False)
    if model is None:
        model = build_model(cfg)
    if cfg.train.sensor_init and resume is None:
        init_sensor_encoder(model, cfg)
    prefill = False
    if datamodule is None:
        # A frozen encoder's BEV encoded before training, when the cache holds every frame: the
        # batches then carry no sensor inputs (bevtraj.train.bev_prefill).
        prefill = cfg.train.freeze_sensor and cfg.uses_sensors
        datamodule = build_datamodule(cfg, sensors=False if prefill else None)
        if prefill and frames_needed(datamodule) > cfg.train.sensor_cache_frames:
            prefill, datamodule = False, build_datamodule(cfg)  # too many frames: sensors in every batch
    module = BEVTrajModule(
        model,
        cfg.optim,
        to_dict(cfg),
        freeze_sensor=cfg.train.freeze_sensor,
        sensor_cache_frames=cfg.train.sensor_cache_frames,
        diagnostics_every=cfg.train.diagnostics_every_n_steps,
    )
    if module.frozen_modules:  # in eval mode on purpose: not worth Lightning's warning
        expect_eval_modules(module.frozen_modules)
    extra = [FrozenBEVPrefill(cfg, cfg.data.batch_size)] if prefill else []
    trainer, best = build_trainer(cfg, [*callbacks, *extra], loggers)
    trainer.fit(module, datamodule=datamodule, ckpt_path=str(resume) if resume else None)
    last = cfg.checkpoint_dir() / f"{LAST}.ckpt"
    score = best.best_model_score
    return FitResult(
        run_dir=cfg.run_dir(),
        best_checkpoint=Path(best.best_model_path) if best.best_model_path else None,
        last_checkpoint=last if last.is_file() else None,
        best_score=float(score) if score is not None else None,
        global_step=int(trainer.global_step),
        module=module,
    )


__all__ = ["CheckpointError", "FitResult", "RNGStateCallback", "build_trainer", "fit", "resolve_resume"]
