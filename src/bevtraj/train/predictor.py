"""A trained checkpoint as a :class:`bevtraj.prediction.Predictor` (``bevtraj.load``, ``bevtraj evaluate
--checkpoint``, ``bevtraj predict``), and the predictions file.

The checkpoint carries its resolved configuration, so the model is rebuilt exactly as it was trained
(any key the checkpoint lacks or has in excess is a clear error, never a silent partial load).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Subset

from bevtraj.conventions import FUTURE_STEPS
from bevtraj.data.collate import collate_samples, split_batch
from bevtraj.data.dataset import WindowDataset
from bevtraj.data.inputs import BEV_LABELS, describe, inputs_at, keep_sensor_inputs
from bevtraj.data.schema import Batch, DataError, Sample, Scene
from bevtraj.data.sources.base import Source, make_source
from bevtraj.data.windows import make_sample, windows_at
from bevtraj.nn.top_mode import check_top_mode
from bevtraj.prediction import Prediction, Predictor, WorldPrediction, concat_predictions, in_world
from bevtraj.progress import progress as progress_bar
from bevtraj.train.checkpoint import CheckpointError, atomic_write_bytes, checkpoint_config, read_checkpoint
from bevtraj.train.config import ConfigError, ExperimentConfig, from_dict
from bevtraj.train.datamodule import model_inputs
from bevtraj.train.module import build_model

_PREFIX = "model."


class CheckpointPredictor:
    """A ``bevtraj train`` checkpoint as a predictor (what :func:`bevtraj.load` returns).

    Args:
        path: The ``.ckpt`` file (e.g. ``runs/tiny/checkpoints/best.ckpt``).
        device: Where the model runs; batches are moved there, outputs come back on the CPU.
        top_mode: Which mode carries the highest probability (``model.top_mode``,
            :mod:`bevtraj.nn.top_mode`); None keeps the checkpoint's.

    Attributes:
        config: The experiment configuration the checkpoint was trained with.
        model: The rebuilt model, in eval mode.
        uses_sensors: Whether batches need sensor inputs (False for the trajectory-only variant and
            for the ``labels`` / ``precomputed`` BEV modes).
        sensor_inputs: The inputs the model reads at "now" (windows without them are selected out).
        vector_map: The vector-map crop the windows must carry (the ``hdmap`` architecture), or None.
        max_agents: Agent slots N of its windows: the ``data.max_agents`` it was trained with
            (``evaluate`` cuts its windows so; the HD-map baseline attends to every agent in range).
        global_step: Optimizer steps of the checkpoint.

    Raises:
        CheckpointError: Missing / truncated / foreign checkpoint, or weights that do not fit the
            model its configuration builds.
    """

    def __init__(
        self, path: str | Path, device: str | torch.device = "cpu", top_mode: str | None = None
    ) -> None:
        self.path = Path(path)
        if top_mode is not None:
            check_top_mode(top_mode)  # before the checkpoint is read
        checkpoint = read_checkpoint(self.path)
        try:
            stored = checkpoint_config(checkpoint, self.path)
            self.config: ExperimentConfig = from_dict(stored, str(self.path))
        except ConfigError as err:
            raise CheckpointError(f"checkpoint {self.path}: its stored config is unusable ({err})") from err
        if top_mode is not None:
            self.config.model.top_mode = top_mode  # an eval-mode rule: the weights are the same
        self.device = torch.device(device)
        self.model = build_model(self.config)
        self.model.load_state_dict(model_weights(checkpoint, self.model.state_dict(), self.path))
        self.model.to(self.device).eval()
        self.uses_sensors = self.config.uses_sensors
        self.sensor_inputs = model_inputs(self.config)
        self.vector_map = self.config.vector_map
        self.max_agents = self.config.data.max_agents
        self.global_step = int(checkpoint.get("global_step", 0))

    @property
    def name(self) -> str:
        if self.config.architecture in ("mlp", "hdmap"):
            return self.config.architecture
        return "bevtraj" if self.config.model.use_bev else "bevtraj-trajectory-only"

    @property
    def stats(self) -> dict[str, int]:
        """Counts of repaired input the model keeps (the HD-map baseline's map repairs; else empty)."""
        return dict(getattr(self.model, "stats", {}))

    @property
    def uses_bev(self) -> bool:
        """Whether the model reads a BEV map (sensors, ``batch.bev_features`` or the label raster)."""
        return self.config.architecture == "bevtraj" and self.config.model.use_bev

    def predict(self, batch: Batch) -> WorldPrediction:
        """Predict the batch's targets, in the target frame and in the world and ego frames.

        Args:
            batch: B windows (:func:`bevtraj.data.collate.collate_samples`); with a ``precomputed``
                BEV, ``batch.bev_features`` (B, C_bev, H, W) must be set.

        Returns:
            trajs (B, K, T, 5), probs (B, K), goals (B, K, 2) in each target's frame, the aux
            (per-layer outputs, deformable sampling locations) and ``trajs_world`` (B, K, T, 2),
            ``goals_world`` (B, K, 2), ``trajs_ego`` (B, K, T, 2) (see :class:`WorldPrediction`).
        """
        self.model.eval()
        with torch.no_grad():
            pred = self.model(batch.to(self.device))
        out = Prediction(
            trajs=pred.trajs.float(),
            probs=pred.probs.float(),
            goals=None if pred.goals is None else pred.goals.float(),
            aux=None if pred.aux is None else pred.aux.map_tensors(_to_cpu),
        )
        return in_world(out, batch)

    def bev(self, batch: Batch) -> torch.Tensor | None:
        """The BEV map the model reads for ``batch``: (B, C_bev, H, W) on the CPU, or None without one."""
        from bevtraj.model.bevtraj import BEVTraj

        if not self.uses_bev or not isinstance(self.model, BEVTraj):
            return None
        self.model.eval()
        with torch.no_grad():
            bev = self.model._bev(batch.to(self.device), None, None)
        return bev.float().cpu()

    def scene_batch(
        self,
        scene: Scene,
        time_index: int,
        agents: Sequence[str] | None = None,
        bev_features: torch.Tensor | None = None,
    ) -> Batch:
        """The windows of ``agents`` at ``time_index`` of ``scene``, as one batch.

        Args:
            scene: Any source's scene (``source.load_scene(name)``).
            time_index: Scene step of "now" (needs the full 2 s history: ``>= 20``).
            agents: Agent ids (None: every agent valid at "now").
            bev_features: (C_bev, H, W) precomputed BEV of that step, for a ``precomputed`` model.

        Returns:
            The batch (B = number of agents, N = the checkpoint's ``data.max_agents`` slots).

        Raises:
            DataError: No full history at ``time_index``, unknown or invalid agents, or inputs the
                checkpoint needs (sensor frame, label raster, precomputed BEV) missing at that step.
        """
        windows = windows_at(scene, time_index, agents)
        t = windows[0].time_index
        where = f"scene {scene.name!r} time index {t}"
        mode = self.config.sensor.mode if self.uses_bev else None
        need = set(self.sensor_inputs) | ({BEV_LABELS} if mode == "labels" else set())
        missing = need - inputs_at(scene, t)
        if missing:
            steps = sorted(scene.sensors if missing - {BEV_LABELS} else scene.bev_labels)
            raise DataError(
                f"{where}: no {describe(missing)} at 'now', which this checkpoint reads (sensor.mode "
                f"{mode!r}; steps that have them: {steps[:8] or 'none'})"
            )
        if mode == "precomputed" and bev_features is None:
            raise DataError(f"{where}: this checkpoint reads precomputed BEV features; pass bev_features=")
        max_agents = self.config.data.max_agents
        samples = [
            make_sample(
                scene, w, max_agents=max_agents, sensors=self.uses_sensors, vector_map=self.vector_map
            )
            for w in windows
        ]
        if self.sensor_inputs:  # a LiDAR model gets no images, as in WindowDataset
            samples = [keep_sensor_inputs(sample, self.sensor_inputs) for sample in samples]
        batch = collate_samples(samples)
        if bev_features is not None:
            batch.bev_features = bev_features.float().unsqueeze(0).expand(len(samples), -1, -1, -1)
        return batch

    def predict_scene(
        self,
        scene: Scene,
        time_index: int,
        agents: Sequence[str] | None = None,
        *,
        bev_features: torch.Tensor | None = None,
        batch_size: int = 32,
    ) -> WorldPrediction:
        """Predict every chosen agent of one scene step; the windows are built here.

        Args:
            scene: The scene.
            time_index: Scene step of "now" (>= 20, the full 2 s history).
            agents: Agent ids (None: every agent valid at "now", ego included, scene order).
            bev_features: (C_bev, H, W) BEV of that step for a ``precomputed`` model.
            batch_size: Agents per forward pass.

        Returns:
            One row per agent, in order (``target_ids``), in the target, world and ego frames.

        Raises:
            DataError: See :meth:`scene_batch`.
        """
        if batch_size < 1:
            raise DataError(f"batch_size must be >= 1, got {batch_size}")
        batch = self.scene_batch(scene, time_index, agents, bev_features)
        parts = [self.predict(part) for part in split_batch(batch, batch_size)]
        return concat_predictions(parts)


def model_weights(
    checkpoint: dict[str, Any], expected: dict[str, torch.Tensor], path: Path
) -> dict[str, torch.Tensor]:
    """The model's weights from a checkpoint's ``state_dict``, checked against the model's own.

    Raises:
        CheckpointError: A missing or unexpected tensor, or one of another shape (named, with both
            shapes), e.g. weights of another ``num_modes`` than the stored config says.
    """
    raw = checkpoint["state_dict"]
    if not isinstance(raw, dict):
        raise CheckpointError(f"checkpoint {path}: 'state_dict' is not a mapping of tensors")
    state = {k[len(_PREFIX) :]: v for k, v in raw.items() if str(k).startswith(_PREFIX)}
    missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or extra:
        raise CheckpointError(
            f"checkpoint {path}: weights do not fit the model of its config "
            f"(missing {missing[:3]}, unexpected {extra[:3]})"
        )
    for name, tensor in state.items():
        if not isinstance(tensor, torch.Tensor):
            raise CheckpointError(f"checkpoint {path}: weight {name!r} is not a tensor")
        if tensor.shape != expected[name].shape:
            raise CheckpointError(
                f"checkpoint {path}: weight {name!r} has shape {tuple(tensor.shape)}, but the model of its "
                f"config needs {tuple(expected[name].shape)} (weights and config disagree)"
            )
    return state


def _to_cpu(value: torch.Tensor) -> torch.Tensor:
    """An aux tensor moved to the CPU, as float32 where floating."""
    return value.detach().float().cpu() if value.is_floating_point() else value.detach().cpu()


PREDICTIONS_FORMAT = "bevtraj-predictions/1"
"""Value of the ``format`` entry of a predictions file (docs/predictions.md)."""


def source_for(
    predictor: CheckpointPredictor,
    source: str | None = None,
    root: str | None = None,
    split: str | None = None,
) -> tuple[Source, str]:
    """The data source to predict on: the given one, or the checkpoint's own (with its options).

    Returns:
        The source and the split to use (default: the checkpoint's validation split), checked.
    """
    data = predictor.config.data
    same = source is None or source == data.source
    name = data.source if source is None else source
    options = dict(data.options) if same else {}
    folder = root if root is not None else (data.root if same else None)
    src = make_source(name, root=folder, **options)
    split = split or data.val_split
    src.check_split(split)
    return src, split


def dataset_for(
    predictor: CheckpointPredictor,
    source: str | None = None,
    root: str | None = None,
    split: str | None = None,
    max_samples: int | None = None,
) -> tuple[Dataset[Sample], str, str]:
    """The windows to predict: the given source/split, or the checkpoint's validation data.

    Returns:
        The dataset, the source name and the split name.
    """
    src, split = source_for(predictor, source, root, split)
    data = predictor.config.data
    ds: Dataset[Sample] = WindowDataset(
        src,
        split,
        max_agents=data.max_agents,
        sensors=predictor.uses_sensors,
        cache_size=data.cache_size,
        require=predictor.sensor_inputs,
        vector_map=predictor.vector_map,
    )
    if max_samples is not None:
        ds = Subset(ds, range(min(max_samples, len(ds))))  # type: ignore[arg-type]
    return ds, src.name, split


def write_predictions(
    predictor: Predictor,
    out: str | Path,
    dataset: Dataset[Sample],
    *,
    source: str = "",
    split: str = "",
    model: str = "",
    checkpoint: str = "",
    batch_size: int = 32,
    progress: bool = True,
) -> int:
    """Predict every window of ``dataset`` and write the ``.npz`` described in docs/predictions.md.

    Args:
        predictor: Any predictor (``predict(batch) -> Prediction``).
        out: Output path (written atomically).
        dataset: Windows as :class:`Sample` objects.
        source: Source name, stored in the file.
        split: Split name, stored in the file.
        model: Model name, stored in the file.
        checkpoint: Checkpoint path, stored in the file.
        batch_size: Windows per batch.
        progress: Show a progress bar.

    Returns:
        The number of windows written (M).
    """
    if len(dataset) == 0:  # type: ignore[arg-type]
        raise DataError(f"source {source!r} split {split!r} has no prediction windows")
    loader = DataLoader(dataset, batch_size=batch_size, collate_fn=collate_samples)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in _ARRAYS}
    ids: list[str] = []
    for batch in progress_bar(loader, desc="predicting", unit="batch", enabled=progress):
        pred = in_world(predictor.predict(batch), batch)
        parts["trajs_target"].append(pred.trajs.float().numpy())
        parts["trajs_world"].append(pred.trajs_world.numpy())
        parts["probs"].append(pred.probs.float().numpy())
        parts["goals_target"].append(pred.goals_target.float().numpy())
        parts["goals_world"].append(pred.goals_world.numpy())
        parts["target_world"].append(pred.target_world.numpy())
        parts["target_to_ego"].append(pred.target_to_ego.numpy())
        parts["time_indices"].append(np.asarray(batch.time_indices, dtype=np.int64))
        ids.extend(pred.sample_ids)
    arrays: dict[str, Any] = {k: np.concatenate(v) for k, v in parts.items()}
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        format=np.array(PREDICTIONS_FORMAT),
        sample_ids=np.array(ids, dtype=str),
        source=np.array(source),
        split=np.array(split),
        checkpoint=np.array(checkpoint),
        model=np.array(model),
        **arrays,
    )
    atomic_write_bytes(Path(out), buffer.getvalue())
    return len(ids)


_ARRAYS = (
    "trajs_target",
    "trajs_world",
    "probs",
    "goals_target",
    "goals_world",
    "target_world",
    "target_to_ego",
    "time_indices",
)


def read_predictions(path: str | Path) -> dict[str, np.ndarray]:
    """Load a predictions file, checking its format and shapes.

    Raises:
        DataError: Not a bevtraj predictions file, or inconsistent shapes.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
    except (OSError, ValueError) as err:
        raise DataError(f"predictions {path}: not a readable .npz ({err})") from err
    if str(out.get("format", "")) != PREDICTIONS_FORMAT:
        raise DataError(f"predictions {path}: format is not {PREDICTIONS_FORMAT!r}")
    m = len(out["sample_ids"])
    k = out["probs"].shape[1] if out["probs"].ndim == 2 else -1
    expect = {
        "trajs_target": (m, k, FUTURE_STEPS, 5),
        "trajs_world": (m, k, FUTURE_STEPS, 2),
        "probs": (m, k),
        "goals_target": (m, k, 2),
        "goals_world": (m, k, 2),
        "target_world": (m, 3),
    }
    for name, shape in expect.items():
        if out[name].shape != shape:
            raise DataError(f"predictions {path}: {name} has shape {out[name].shape}, expected {shape}")
    return out
