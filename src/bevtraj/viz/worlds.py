"""A scene picture: the S joint worlds assembled from every agent's modes (paper Sec. V-D).

:func:`bevtraj.eval.multiworld.assemble_worlds` matches each agent's K modes to S worlds (one mode of
every agent per world, sustained near-collisions avoided); each panel shows one world: every agent's
history and its mode in that world over the step's BEV, the ground-truth futures dashed, and the
world's probability in the title. Ego frame (:mod:`bevtraj.viz.draw`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np

from bevtraj.conventions import BEV_RANGE_M
from bevtraj.data.schema import Batch
from bevtraj.eval.multiworld import JointWorlds, WorldAssemblyConfig, assemble_worlds
from bevtraj.prediction import Prediction
from bevtraj.viz.bev_image import label_image
from bevtraj.viz.draw import bev_axes, draw_image, new_figure, plot_xy, save, to_ego


@dataclass(frozen=True)
class WorldsPicture:
    """What :func:`plot_worlds` drew.

    Attributes:
        path: The PNG.
        worlds: The assembled worlds (``trajs`` (A, S, T, 2) in the ego frame).
        histories: Per agent, its (t_valid, 2) ego-frame past.
    """

    path: Path
    worlds: JointWorlds
    histories: list[np.ndarray]


def ego_frame_modes(batch: Batch, pred: Prediction) -> np.ndarray:
    """(A, K, T, 2) every target's modes in the ego frame (all windows share one ego frame at one step)."""
    return np.stack([to_ego(batch, i, pred.trajs[i, :, :, :2]) for i in range(batch.batch_size)])


def plot_worlds(
    batch: Batch,
    pred: Prediction,
    path: str | Path,
    *,
    config: WorldAssemblyConfig | None = None,
    bev_rgb: np.ndarray | None = None,
    range_m: float = BEV_RANGE_M,
    title: str = "",
) -> WorldsPicture:
    """Assemble and draw the joint worlds of one scene step.

    Args:
        batch: One window per agent of the same scene step (``predictor.scene_batch(scene, t)``).
        pred: Its prediction (``predictor.predict_scene(scene, t)``): trajs (A, K, T, 5), probs (A, K).
        path: Output PNG.
        config: World assembly settings (default: S = min(6, K) worlds, the paper's costs).
        bev_rgb: (H, W, 3) background (default: the label raster of the first window, if any).
        range_m: Half extent of the BEV (metres).
        title: Figure title (default: scene and step).

    Returns:
        The :class:`WorldsPicture`.

    Raises:
        ValueError: Windows of different scene steps, or fewer modes than worlds.
    """
    steps = {(s, t) for s, t in zip(batch.scenes, batch.time_indices, strict=True)}
    if len(steps) > 1:
        raise ValueError(f"plot_worlds needs the windows of one scene step, got {sorted(steps)[:3]}")
    k = pred.num_modes
    cfg = config or WorldAssemblyConfig(num_worlds=min(6, k))
    modes = ego_frame_modes(batch, pred)
    worlds = assemble_worlds(modes, pred.probs.detach().double().cpu().numpy(), config=cfg)
    if bev_rgb is None and batch.bev_labels is not None:
        bev_rgb = label_image(batch.bev_labels[0].cpu().numpy())
    histories = [
        to_ego(batch, i, batch.agents_past[i, 0, :, :2][batch.agents_past_valid[i, 0]])
        for i in range(batch.batch_size)
    ]
    futures = [
        to_ego(batch, i, batch.agents_future[i, 0, :, :2][batch.agents_future_valid[i, 0]])
        for i in range(batch.batch_size)
    ]
    s = cfg.num_worlds
    cols = min(3, s)
    fig, axes = new_figure(math.ceil(s / cols), cols, panel=(4.2, 4.2))
    cmap = matplotlib.colormaps["tab10"]
    for w, ax in enumerate(axes.flat):
        if w >= s:
            ax.set_axis_off()
            continue
        draw_image(ax, bev_rgb, range_m)
        for a in range(batch.batch_size):
            colour = cmap(a % 10)
            if len(futures[a]):
                h, v = plot_xy(futures[a])
                ax.plot(h, v, color="0.2", lw=0.8, ls="--", zorder=2)
            h, v = plot_xy(histories[a])
            ax.plot(h, v, color=colour, lw=1.6, zorder=3)
            h, v = plot_xy(worlds.trajs[a, w])
            ax.plot(h, v, color=colour, lw=1.2, alpha=0.9, zorder=4)
            ax.scatter(h[-1:], v[-1:], color=colour, s=8, zorder=5)
        bev_axes(ax, range_m, f"world {w + 1}: p = {worlds.probs[w]:.2f}")
    sid = title or (f"{batch.scenes[0]} at step {batch.time_indices[0]}" if batch.scenes else "")
    fig.suptitle(
        f"{sid}: {batch.batch_size} agents, {s} joint worlds (solid: the world's mode of each agent, "
        "dashed: ground truth)",
        fontsize=9,
    )
    return WorldsPicture(save(fig, path, dpi=90), worlds, histories)
