"""Experiment configuration: structured OmegaConf configs, YAML files and ``key=value`` overrides.

A config file is YAML with the sections of :class:`ExperimentConfig` (``preset``, ``architecture``,
``loss``, ``model``, ``sensor``, ``mlp``, ``hdmap``, ``data``, ``optim``, ``train``), each optional.
``preset`` ("tiny" | "paper") picks the base model and sensor-encoder sizes and ``loss`` ("paper" | "wta") the
base loss recipe (default: the preset's own); the file and then the command-line overrides are merged
on top, so an explicit ``model.loss.*`` value always wins over the recipe it starts from.
``architecture`` is ``bevtraj``, ``mlp`` (the plain MLP baseline, :mod:`bevtraj.baselines.mlp`) or
``hdmap`` (the vector-map transformer, :mod:`bevtraj.baselines.hdmap`, whose section ``hdmap`` holds
its map range ``hdmap.map_range_m``: 50 m by default, ``inf`` for the full map; only this
architecture makes the data carry vector-map crops, :attr:`ExperimentConfig.vector_map`).
A file may start from another one with ``extends: NAME_OR_PATH`` (packaged names: ``tiny``,
``paper``, ``nuscenes``, ``av2``, ``demo``). Every key and type is checked against the dataclasses
before anything is built, so a typo is a one-line :class:`ConfigError`, never a crash mid-training.
``model.bev_channels`` is derived from ``sensor.out_channels``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from bevtraj.baselines.hdmap import HDMapConfig
from bevtraj.baselines.mlp import MLPConfig
from bevtraj.conventions import MAX_AGENTS
from bevtraj.data.map_crop import VectorMapConfig
from bevtraj.errors import InputError
from bevtraj.model.config import LOSS_RECIPES, ModelConfig, loss_preset, model_preset, resolve
from bevtraj.model.presets import PRESETS
from bevtraj.model.sensor_encoder.config import SensorEncoderConfig, sensor_encoder_preset
from bevtraj.train.checkpoint import atomic_write_text
from bevtraj.train.derived import contradiction, set_followers
from bevtraj.train.schedule import OptimConfig

ARCHITECTURES: tuple[str, ...] = ("bevtraj", "mlp", "hdmap")
ROOT_REQUIRED: tuple[str, ...] = ("nuscenes", "av2", "scenarionet")
"""Sources whose data lives in a user folder (``data.root`` must be set)."""
CONFIG_FILE = "config.yaml"
"""Name of the resolved config written beside the checkpoints."""


class ConfigError(InputError):
    """A config file or override that does not fit :class:`ExperimentConfig`."""


@dataclass
class DataConfig:
    """Where the windows come from and how they are batched.

    Attributes:
        source: Source name (``sim``, ``nuscenes``, ``av2``, ``scenarionet``).
        root: Dataset folder (for ``sim``: the cache folder of the generated world).
        options: Extra keyword options of the source constructor.
        train_split: Split used for training.
        val_split: Split used for validation and for picking the best checkpoint.
        batch_size: Per-process batch size (the global batch is batch_size x devices x nodes).
        val_batch_size: Validation batch size (null: batch_size).
        num_workers: DataLoader worker processes per training process.
        max_agents: Agent slots N per sample.
        sensors: Load sensor inputs (LiDAR / cameras); off for the trajectory-only variant.
        max_train_samples: Optional cap on the training windows (evenly spread).
        max_val_samples: Optional cap on the validation windows.
        cache_size: Scenes kept in memory per process.
        memoize_samples: Keep every built sample in memory (per process), so a split that fits
            is built once rather than once per epoch (the demo world: ~2,100 windows).
        group_by_frame: Training batches keep the targets of one sensor frame together, so the model
            computes each frame's BEV (sensor encoder, reductions, encoder BDA) once per batch.
    """

    source: str = "sim"
    root: str | None = None
    options: dict[str, Any] = field(default_factory=dict)
    train_split: str = "train"
    val_split: str = "val"
    batch_size: int = 8
    val_batch_size: int | None = None
    num_workers: int = 0
    max_agents: int = MAX_AGENTS
    sensors: bool = True
    max_train_samples: int | None = None
    max_val_samples: int | None = None
    cache_size: int = 8
    memoize_samples: bool = False
    group_by_frame: bool = False


@dataclass
class TrainConfig:
    """The Lightning loop: length, hardware, logging, checkpoints.

    Attributes:
        seed: Seed of weights, data order and dropout (``seed_everything(workers=True)``).
        max_epochs: Epochs to train.
        max_steps: Optimizer steps to train (-1: no limit).
        max_time: Wall-clock budget ``DD:HH:MM:SS`` (null: none); the run stops cleanly with a
            checkpoint when it is spent.
        accelerator: ``auto``, ``cpu``, ``gpu`` ...
        devices: ``auto``, a count (``"4"``) or a list of ids (``"0,1"``).
        num_nodes: Nodes (multi-node DDP, e.g. SLURM or torchrun).
        strategy: ``auto`` (DDP when more than one process), ``ddp``, ``ddp_spawn``.
        find_unused_parameters: DDP option (needed when some branch is skipped, e.g. use_bev off).
        sync_batchnorm: Convert BatchNorms to SyncBatchNorm under DDP (the authors had none).
        precision: Lightning precision (``32-true``, ``bf16-mixed``, ``16-mixed``).
        accumulate_grad_batches: Batches per optimizer step.
        val_every_n_epochs: Validation period in epochs.
        val_every_n_steps: Validation period in optimizer steps instead (0: per epoch); gives
            learning curves at a fixed step grid.
        checkpoint_every_n_steps: Also refresh ``last.ckpt`` every n optimizer steps (0: only at
            validation and at the end).
        log_every_n_steps: Logging period.
        diagnostics_every_n_steps: Log the gradient norm of every loss term alone every this many
            optimizer steps (one extra backward per term; 0 = off).
        progress_bar: Show the progress bar.
        deterministic: ``torch.use_deterministic_algorithms`` (slower on GPU).
        limit_train_batches: Fraction (<= 1.0) or count (> 1) of training batches per epoch.
        limit_val_batches: Fraction or count of validation batches.
        num_sanity_val_steps: Validation batches run before training to catch errors early.
        out_dir: Parent folder of runs.
        name: Run folder name under ``out_dir`` (checkpoints/, tensorboard/, csv/ inside).
        sensor_init: A ``bevtraj pretrain`` checkpoint whose weights initialise the sensor encoder
            (as the paper starts from a map-segmentation checkpoint); ignored when resuming.
        freeze_sensor: Keep the sensor encoder fixed (eval mode, no gradients) and compute each
            sensor frame's BEV once (:mod:`bevtraj.train.bev_cache`); needs ``sensor_init``.
        sensor_cache_frames: Frames the frozen-BEV cache keeps in memory.
        resume: Checkpoint to resume from, or ``last`` (the run folder's last.ckpt; a fresh
            start when there is none).
        overwrite: Start afresh in a run folder that holds an earlier run's checkpoints, deleting
            them (without it, and without ``resume``, such a folder is refused).
    """

    seed: int = 0
    max_epochs: int = 15
    max_steps: int = -1
    max_time: str | None = None
    accelerator: str = "auto"
    devices: str = "auto"
    num_nodes: int = 1
    strategy: str = "auto"
    find_unused_parameters: bool = True
    sync_batchnorm: bool = True
    precision: str = "32-true"
    accumulate_grad_batches: int = 1
    val_every_n_epochs: int = 1
    val_every_n_steps: int = 0
    checkpoint_every_n_steps: int = 0
    log_every_n_steps: int = 10
    diagnostics_every_n_steps: int = 0
    progress_bar: bool = True
    deterministic: bool = False
    limit_train_batches: float = 1.0
    limit_val_batches: float = 1.0
    num_sanity_val_steps: int = 2
    out_dir: str = "runs"
    name: str = "bevtraj"
    resume: str | None = None
    overwrite: bool = False
    sensor_init: str | None = None
    freeze_sensor: bool = False
    sensor_cache_frames: int = 4096


@dataclass
class ExperimentConfig:
    """Everything a training run needs; saved, resolved, beside every checkpoint."""

    preset: str = "tiny"
    architecture: str = "bevtraj"
    loss: str | None = None
    model: ModelConfig = field(default_factory=lambda: model_preset("tiny"))
    sensor: SensorEncoderConfig = field(default_factory=lambda: sensor_encoder_preset("tiny"))
    mlp: MLPConfig = field(default_factory=MLPConfig)
    hdmap: HDMapConfig = field(default_factory=HDMapConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    @property
    def uses_sensors(self) -> bool:
        """Whether the model reads LiDAR / cameras (so the data must load them)."""
        return bool(
            self.architecture == "bevtraj"
            and self.data.sensors
            and self.model.use_bev
            and self.sensor.reads_sensors
        )

    @property
    def vector_map(self) -> VectorMapConfig | None:
        """The vector-map crop the samples must carry: the ``hdmap`` model's, None for the others."""
        return self.hdmap.crop() if self.architecture == "hdmap" else None

    def run_dir(self) -> Path:
        return Path(self.train.out_dir) / self.train.name

    def checkpoint_dir(self) -> Path:
        return self.run_dir() / "checkpoints"


def packaged_configs() -> list[str]:
    """Names of the YAML configs shipped in ``bevtraj/configs``."""
    folder = resources.files("bevtraj") / "configs"
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def config_path(name_or_path: str | Path) -> Path:
    """A packaged config name (``tiny``) or a YAML path -> the file.

    Raises:
        FileNotFoundError: Naming the packaged configs when neither exists.
    """
    path = Path(name_or_path)
    # A folder named like a packaged config (a demo's ``--out demo``) must not shadow it.
    if path.suffix in (".yaml", ".yml") or path.is_file():
        if not path.is_file():
            raise FileNotFoundError(f"config file {path} not found")
        return path
    packaged = resources.files("bevtraj") / "configs" / f"{name_or_path}.yaml"
    if packaged.is_file():
        return Path(str(packaged))
    raise FileNotFoundError(
        f"config {str(name_or_path)!r} is neither a YAML file nor a packaged config "
        f"({', '.join(packaged_configs())})"
    )


def _read_yaml(path: Path, seen: tuple[Path, ...] = ()) -> DictConfig:
    """The file's YAML with its ``extends`` chain merged underneath (untyped)."""
    if path.resolve() in seen:
        raise ConfigError(f"config {path}: 'extends' loops back to itself")
    try:
        raw = OmegaConf.load(path)
    except Exception as err:
        raise ConfigError(f"config {path}: not valid YAML ({err})") from err
    if not isinstance(raw, DictConfig):
        raise ConfigError(f"config {path}: the top level must be a mapping of sections")
    parent = raw.pop("extends", None)
    if parent is None:
        return raw
    if not isinstance(parent, str):
        raise ConfigError(f"config {path}: 'extends' must be a config name or path, got {parent!r}")
    if "/" in parent or parent.endswith((".yaml", ".yml")):
        base_path = Path(parent) if Path(parent).is_absolute() else path.parent / parent
        if not base_path.is_file():
            raise ConfigError(f"config {path}: extends {parent!r}, which is not a file ({base_path})")
    else:
        base_path = config_path(parent)
    merged = OmegaConf.merge(_read_yaml(base_path, (*seen, path.resolve())), raw)
    assert isinstance(merged, DictConfig)
    return merged


def _parse_overrides(overrides: Sequence[str]) -> DictConfig:
    for item in overrides:
        key, sep, _ = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"override {item!r} is not of the form key=value (e.g. train.max_epochs=3)")
    try:
        return OmegaConf.from_dotlist(list(overrides))
    except OmegaConfBaseException as err:
        raise ConfigError(f"overrides: {_one_line(err)}") from err


def _one_line(err: OmegaConfBaseException) -> str:
    msg = str(getattr(err, "msg", None) or err).strip().splitlines()[0]
    key = getattr(err, "full_key", None)
    return f"{key}: {msg}" if key else msg


def load_config(source: str | Path | None = None, overrides: Sequence[str] = ()) -> ExperimentConfig:
    """Build the experiment config from a packaged name / YAML path and ``key=value`` overrides.

    Args:
        source: Packaged config name, YAML path, or None for the defaults (tiny).
        overrides: Dotted ``section.key=value`` strings, applied last.

    Returns:
        The checked, resolved configuration.

    Raises:
        ConfigError: Unknown key, wrong type, bad value, or a broken YAML file (one line, naming the
            key and the file).
        FileNotFoundError: When ``source`` is neither a file nor a packaged name.
    """
    where = "defaults" if source is None else str(source)
    file_cfg = OmegaConf.create({}) if source is None else _read_yaml(config_path(source))
    cli_cfg = _parse_overrides(overrides)
    preset = cli_cfg.get("preset", file_cfg.get("preset", "tiny"))
    loss = cli_cfg.get("loss", file_cfg.get("loss", None))
    base = OmegaConf.structured(_base(preset, loss, where))
    for label, layer in ((where, file_cfg), ("command line", cli_cfg)):
        try:
            base = OmegaConf.merge(base, layer)
        except OmegaConfBaseException as err:
            raise ConfigError(f"config {label}: {_one_line(err)}") from err
    try:
        cfg = OmegaConf.to_object(base)
    except OmegaConfBaseException as err:
        raise ConfigError(f"config {where}: {_one_line(err)}") from err
    assert isinstance(cfg, ExperimentConfig)
    finalize(cfg, where)
    problem = contradiction(cfg, set_followers((file_cfg, cli_cfg)))
    if problem is not None:  # a nested copy set by hand would otherwise be overwritten silently
        raise ConfigError(f"config {where}: {problem}")
    return cfg


def _base(preset: Any, loss: Any, where: str) -> ExperimentConfig:
    """The defaults a config file and its overrides are merged onto: preset sizes, loss recipe."""
    if preset not in PRESETS:
        raise ConfigError(f"config {where}: preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    if loss is not None and loss not in LOSS_RECIPES:
        raise ConfigError(f"config {where}: loss must be one of {', '.join(LOSS_RECIPES)}, got {loss!r}")
    model = model_preset(preset)
    if loss is not None:
        model.loss = loss_preset(loss)
    return ExperimentConfig(preset=preset, loss=loss, model=model, sensor=sensor_encoder_preset(preset))


def finalize(cfg: ExperimentConfig, where: str = "config") -> ExperimentConfig:
    """Derive the dependent values and check the ranges; returns ``cfg`` (modified in place)."""
    # The sensor config owns the BEV's extent and channels (bevtraj.train.derived.FOLLOWERS).
    cfg.model.bev_channels = int(cfg.sensor.bev_channels)
    cfg.model.bev_range_m = float(cfg.sensor.bev_range_m)
    cfg.model.bev_size = int(cfg.sensor.bev_size)
    if cfg.architecture not in ARCHITECTURES:
        raise ConfigError(
            f"config {where}: architecture must be one of {', '.join(ARCHITECTURES)}, "
            f"got {cfg.architecture!r}"
        )
    try:
        cfg.model = resolve(cfg.model)
        cfg.sensor.validate()
        cfg.mlp.validate()
        cfg.hdmap.validate()
    except ValueError as err:
        raise ConfigError(f"config {where}: {err}") from err
    checks: list[tuple[bool, str]] = [
        (cfg.data.batch_size >= 1, f"data.batch_size must be >= 1, got {cfg.data.batch_size}"),
        (cfg.data.num_workers >= 0, f"data.num_workers must be >= 0, got {cfg.data.num_workers}"),
        ("root" not in cfg.data.options, "data.options.root: give the dataset folder as data.root"),
        (cfg.optim.lr > 0, f"optim.lr must be > 0, got {cfg.optim.lr}"),
        (0 <= cfg.optim.final_lr <= cfg.optim.lr, "optim.final_lr must be in [0, optim.lr]"),
        (cfg.optim.weight_decay >= 0, "optim.weight_decay must be >= 0"),
        (cfg.optim.grad_clip >= 0, "optim.grad_clip must be >= 0 (0 = off)"),
        (
            0 <= cfg.optim.warmup_epochs <= cfg.optim.schedule_epochs,
            "need 0 <= optim.warmup_epochs <= optim.schedule_epochs",
        ),
        (
            cfg.train.max_epochs >= 1 or cfg.train.max_steps >= 1,
            "train.max_epochs or train.max_steps must be >= 1",
        ),
        (cfg.train.num_nodes >= 1, "train.num_nodes must be >= 1"),
        (cfg.train.accumulate_grad_batches >= 1, "train.accumulate_grad_batches must be >= 1"),
        (cfg.train.checkpoint_every_n_steps >= 0, "train.checkpoint_every_n_steps must be >= 0"),
        (cfg.train.diagnostics_every_n_steps >= 0, "train.diagnostics_every_n_steps must be >= 0"),
        (cfg.train.val_every_n_steps >= 0, "train.val_every_n_steps must be >= 0"),
        (cfg.optim.warmup_steps >= -1, "optim.warmup_steps must be >= 0 (or -1: use warmup_epochs)"),
        (cfg.optim.schedule_steps >= -1, "optim.schedule_steps must be >= 0 (or -1: use schedule_epochs)"),
        (
            cfg.train.strategy in ("auto", "ddp", "ddp_spawn", "ddp_notebook"),
            f"train.strategy must be auto, ddp, ddp_spawn or ddp_notebook, got {cfg.train.strategy!r}",
        ),
    ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(f"config {where}: {message}")
    if cfg.train.freeze_sensor and not (cfg.train.sensor_init or cfg.train.resume):
        raise ConfigError(
            f"config {where}: train.freeze_sensor keeps the sensor encoder fixed, so it needs "
            "train.sensor_init=PRETRAIN.ckpt (a `bevtraj pretrain` checkpoint)"
        )
    if cfg.train.freeze_sensor and not cfg.uses_sensors:
        raise ConfigError(
            f"config {where}: train.freeze_sensor needs a model that reads sensors "
            f"(architecture bevtraj, model.use_bev true, sensor.mode fused / lidar / camera)"
        )
    if cfg.train.sensor_cache_frames < 1:
        raise ConfigError(f"config {where}: train.sensor_cache_frames must be >= 1")
    if cfg.data.root is None and cfg.data.source in ROOT_REQUIRED:
        raise ConfigError(f"config {where}: source {cfg.data.source!r} needs data.root=/path/to/the/dataset")
    parse_devices(cfg.train.devices)
    if cfg.train.max_time is not None:
        parse_max_time(cfg.train.max_time)
    return cfg


def parse_devices(devices: str) -> int | str | list[int]:
    """``"auto"`` -> "auto", ``"4"`` -> 4, ``"0,1"`` -> [0, 1]."""
    text = str(devices).strip()
    if text == "auto":
        return "auto"
    try:
        if "," in text:
            return [int(v) for v in text.split(",") if v.strip()]
        count = int(text)
    except ValueError as err:
        raise ConfigError(
            f"train.devices must be auto, a count or a comma list of ids, got {devices!r}"
        ) from err
    if count == 0 or count < -1:
        raise ConfigError(f"train.devices must be >= 1 (or -1 for all), got {count}")
    return count


def parse_max_time(value: str) -> dict[str, int]:
    """``DD:HH:MM:SS`` (or ``HH:MM:SS`` / ``MM:SS``) -> Lightning's max_time dict."""
    parts = str(value).strip().split(":")
    try:
        numbers = [int(p) for p in parts]
    except ValueError as err:
        raise ConfigError(f"train.max_time must be DD:HH:MM:SS, got {value!r}") from err
    if not 1 <= len(numbers) <= 4 or min(numbers) < 0:
        raise ConfigError(f"train.max_time must be DD:HH:MM:SS, got {value!r}")
    numbers = [0] * (4 - len(numbers)) + numbers
    return dict(zip(("days", "hours", "minutes", "seconds"), numbers, strict=True))


def to_dict(cfg: ExperimentConfig) -> dict[str, Any]:
    """The configuration as a plain nested dict (what checkpoints store)."""
    out = OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)
    assert isinstance(out, dict)
    return out  # type: ignore[return-value]


def from_dict(data: dict[str, Any], where: str = "checkpoint") -> ExperimentConfig:
    """Rebuild a checked :class:`ExperimentConfig` from :func:`to_dict` output."""
    base = OmegaConf.structured(_base(data.get("preset", "tiny"), data.get("loss"), where))
    try:
        cfg = OmegaConf.to_object(OmegaConf.merge(base, OmegaConf.create(data)))
    except OmegaConfBaseException as err:
        raise ConfigError(f"config {where}: {_one_line(err)}") from err
    assert isinstance(cfg, ExperimentConfig)
    return finalize(cfg, where)


def to_yaml(cfg: ExperimentConfig) -> str:
    return OmegaConf.to_yaml(OmegaConf.structured(cfg))


def save_config(cfg: ExperimentConfig, path: str | Path) -> Path:
    """Write the resolved configuration as YAML, atomically."""
    path = Path(path)
    atomic_write_text(path, to_yaml(cfg))
    return path
