"""The three pictures that explain a trained model on one scene step (window, joint worlds, channels).

Used by ``bevtraj demo`` (on its trained BEVTraj) and by ``scripts/readme_pictures.py``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bevtraj.conventions import CURRENT_INDEX
from bevtraj.data.schema import Scene
from bevtraj.viz.channels import plot_channels
from bevtraj.viz.window import plot_window
from bevtraj.viz.worlds import plot_worlds


def default_time(scene: Scene, predictor: Any) -> int:
    """The first step with a full history and the inputs the checkpoint needs (sensors or labels),
    else the middle of the steps with a full history."""
    needs: Any = None
    if predictor.uses_sensors:
        needs = scene.sensors
    elif predictor.uses_bev and predictor.config.sensor.mode == "labels":
        needs = scene.bev_labels
    if needs is not None:
        usable = sorted(t for t in needs if t >= CURRENT_INDEX)
        if usable:
            return int(usable[0])
    return CURRENT_INDEX + max(0, scene.num_steps - 1 - CURRENT_INDEX) // 2


def explain_scene(predictor: Any, scene: Scene, folder: Path, label: str, prefix: str = "viz") -> list[Path]:
    """Draw ``prefix``_window / _worlds / _channels.png for ``scene`` at :func:`default_time`.

    The window picture is of the agent near the ego (within half the BEV range) that moves most
    over its future; the worlds picture assembles every agent of the step.

    Args:
        predictor: A BEV-reading :class:`~bevtraj.train.predictor.CheckpointPredictor`.
        scene: The scene.
        folder: Where the PNGs go.
        label: What the titles call the model (e.g. ``"tiny BEVTraj after 600 steps"``).
        prefix: File name prefix.

    Returns:
        The three paths.
    """
    t = default_time(scene, predictor)
    batch = predictor.scene_batch(scene, t)
    pred = predictor.predict(batch)
    bev = predictor.bev(batch)
    if bev is None:
        raise ValueError("explain_scene: the model reads no BEV")
    future = batch.agents_future[:, 0, :, :2]
    range_m = predictor.config.model.bev_range_m
    near = batch.target_to_ego[:, :2].norm(dim=-1) < 0.5 * range_m
    moved = (future[:, -1] - future[:, 0]).norm(dim=-1) * batch.agents_future_valid[:, 0].all(-1) * near
    index = int(np.argmax(moved.numpy()))
    name = batch.sample_ids[index]
    return [
        plot_window(
            batch,
            index,
            pred,
            folder / f"{prefix}_window.png",
            bev=bev,
            range_m=range_m,
            title=f"{name} ({label})",
        ).path,
        plot_worlds(batch, pred, folder / f"{prefix}_worlds.png", range_m=range_m).path,
        plot_channels(
            bev[index].numpy(),
            folder / f"{prefix}_channels.png",
            range_m=range_m,
            title=f"BEV channels of {name} ({label})",
        ).path,
    ]
