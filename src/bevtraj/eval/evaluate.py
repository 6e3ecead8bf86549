"""Run a predictor over a source's split and score it with the official metric definitions.

Only windows whose target has all 60 future steps valid are scored (the target frame ground truth
of slot 0). Protocols:

* ``paper``: the paper's columns over all 60 steps at 10 Hz;
* ``av2``: Argoverse 2 (k = 6) over all 60 steps;
* ``nuscenes``: nuScenes (k = 1, 5, 10) on the 12 real 2 Hz points ``NUSCENES_EVAL_STEPS``; refused
  when a scored window's future is not a real measurement at those steps.

Per-tag slices (``Sample.tags``) and an ``ego`` slice (windows whose target is the ego) are added
when present; with an ego slice, ``others`` holds the other agents' windows (Table XIII's two rows).
``ego_targets`` adds the ego as a target at every frame of the source's windows (the source's own
selection usually leaves it out).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader

from bevtraj.conventions import FUTURE_STEPS, NUSCENES_EVAL_STEPS
from bevtraj.data.collate import collate_samples
from bevtraj.data.dataset import WindowDataset
from bevtraj.data.schema import DataError
from bevtraj.data.sources.base import Source
from bevtraj.eval.metrics import (
    av2_metrics_per_agent,
    mean_over_agents,
    nuscenes_metrics_per_agent,
    paper_metrics_per_agent,
)
from bevtraj.prediction import Predictor, agent_slots
from bevtraj.progress import progress as progress_bar

PROTOCOLS: tuple[str, ...] = ("paper", "nuscenes", "av2")

_PER_AGENT: dict[str, Callable[[np.ndarray, np.ndarray, np.ndarray], dict[str, np.ndarray]]] = {
    "paper": lambda trajs, probs, gt: paper_metrics_per_agent(trajs, probs, gt),
    "nuscenes": lambda trajs, probs, gt: nuscenes_metrics_per_agent(
        trajs[:, :, list(NUSCENES_EVAL_STEPS)], probs, gt[:, list(NUSCENES_EVAL_STEPS)], ks=(1, 5, 10)
    ),
    "av2": lambda trajs, probs, gt: av2_metrics_per_agent(trajs, probs, gt, k=6),
}


def evaluate(
    predictor: Predictor,
    source: Source,
    split: str,
    protocols: Sequence[str] = PROTOCOLS,
    batch_size: int = 32,
    progress: bool = True,
    *,
    max_agents: int | None = None,
    num_workers: int = 0,
    device: str | torch.device = "cpu",
    ego_targets: bool = False,
) -> dict[str, Any]:
    """Score ``predictor`` on every window of ``source``'s ``split``.

    Args:
        predictor: Anything with ``predict(batch) -> Prediction``; sensors are loaded unless it
            has ``uses_sensors = False``, and windows without the inputs named in its optional
            ``sensor_inputs`` (e.g. ``{"lidar"}``) are selected out; its optional ``vector_map``
            (a :class:`~bevtraj.data.map_crop.VectorMapConfig`) puts the map crop in the batches.
        source: The dataset adapter.
        split: Split name.
        protocols: Any of ``paper``, ``nuscenes``, ``av2``.
        batch_size: Windows per batch.
        progress: Show progress bars (index build and windows).
        max_agents: Agent slots per sample (None: the predictor's own ``max_agents``, a
            checkpoint's ``data.max_agents``, else ``MAX_AGENTS``; :func:`~bevtraj.prediction.agent_slots`).
        num_workers: DataLoader workers.
        device: Where the batches go before ``predict``.
        ego_targets: Also predict the ego at every frame (see the module docstring).

    Returns:
        ``{"num_windows", "num_scored", "protocols": {name: {metric: value}}, "slices":
        {slice: {"num_scored", "protocols": {...}}}}``.

    Raises:
        DataError: Unknown protocol, no scorable window, or a protocol that the data cannot support.
        ValueError: Bad batch size or predictions of the wrong shape.
    """
    unknown = [p for p in protocols if p not in PROTOCOLS]
    if unknown or not protocols:
        raise DataError(
            f"unknown protocol(s) {unknown or list(protocols)}; choose from {', '.join(PROTOCOLS)}"
        )
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    sensors = bool(getattr(predictor, "uses_sensors", True))
    require = frozenset(getattr(predictor, "sensor_inputs", ()))
    dataset = WindowDataset(
        source,
        split,
        max_agents=agent_slots(predictor, max_agents),
        sensors=sensors,
        progress=progress,
        require=require,
        ego_targets=ego_targets,
        vector_map=getattr(predictor, "vector_map", None),
    )
    if len(dataset) == 0:
        raise DataError(f"{source.name}/{split}: no prediction windows to evaluate")
    loader = DataLoader(
        dataset, batch_size=batch_size, shuffle=False, collate_fn=collate_samples, num_workers=num_workers
    )
    gathered = _run(predictor, loader, len(dataset), device, progress)
    full = gathered["valid"].all(axis=1)
    if not full.any():
        raise DataError(f"{source.name}/{split}: no window has a fully valid 6 s future to score")
    scored = {name: array[full] for name, array in gathered.items() if isinstance(array, np.ndarray)}
    tags = [tag for tag, keep in zip(gathered["tags"], full, strict=True) if keep]

    if "nuscenes" in protocols:
        steps = list(NUSCENES_EVAL_STEPS)
        not_real = ~scored["keyframe"][:, steps].all(axis=1)
        if not_real.any():
            raise DataError(
                f"{source.name}/{split}: the nuScenes protocol needs real (keyframe) ground truth at "
                f"future steps {steps[0]}, {steps[1]}, ..., {steps[-1]}, but {int(not_real.sum())} of "
                f"{len(not_real)} windows have interpolated points there; use --protocol paper or av2"
            )
    per_agent = {name: _PER_AGENT[name](scored["trajs"], scored["probs"], scored["gt"]) for name in protocols}
    slices: dict[str, np.ndarray] = {}
    for tag in sorted(set().union(*tags)) if tags else []:
        slices[tag] = np.array([tag in t for t in tags], dtype=bool)
    if scored["is_ego"].any():
        slices["ego"] = scored["is_ego"]
        if not scored["is_ego"].all():
            slices["others"] = ~scored["is_ego"]
    return {
        "num_windows": len(dataset),
        "num_scored": int(full.sum()),
        "num_skipped_scenes": len(dataset.skipped),
        "protocols": {name: mean_over_agents(values) for name, values in per_agent.items()},
        "slices": {
            name: {
                "num_scored": int(mask.sum()),
                "protocols": {p: mean_over_agents(v, mask) for p, v in per_agent.items()},
            }
            for name, mask in slices.items()
        },
    }


def _run(
    predictor: Predictor, loader: DataLoader, total: int, device: str | torch.device, progress: bool
) -> Mapping[str, Any]:
    """Predict every batch; return trajs (M, K, T, 2), probs, gt (M, T, 2), masks and tags."""
    trajs, probs, gt, valid, keyframe, is_ego = [], [], [], [], [], []
    tags: list[frozenset[str]] = []
    bar = progress_bar(total=total, desc="evaluating", unit="window", enabled=progress)
    with torch.no_grad(), bar:
        for batch in loader:
            pred = predictor.predict(batch.to(device))
            b = batch.batch_size
            if pred.trajs.ndim != 4 or pred.trajs.shape[0] != b or pred.trajs.shape[2] != FUTURE_STEPS:
                raise ValueError(
                    f"predictor returned trajs of shape {tuple(pred.trajs.shape)}, expected "
                    f"({b}, K, {FUTURE_STEPS}, 5)"
                )
            trajs.append(pred.trajs[..., :2].detach().cpu().double().numpy())
            probs.append(pred.probs.detach().cpu().double().numpy())
            gt.append(batch.agents_future[:, 0, :, :2].double().numpy())
            valid.append(batch.agents_future_valid[:, 0].numpy())
            keyframe.append(batch.future_keyframe.numpy())
            is_ego.append((batch.ego_slot == 0).numpy())
            tags.extend(batch.tags)
            bar.update(b)
    return {
        "trajs": np.concatenate(trajs),
        "probs": np.concatenate(probs),
        "gt": np.concatenate(gt),
        "valid": np.concatenate(valid),
        "keyframe": np.concatenate(keyframe),
        "is_ego": np.concatenate(is_ego),
        "tags": tags,
    }
