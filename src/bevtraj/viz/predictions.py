"""PNG plots of predictions over the bird's-eye view, in the ego frame (the demo's picture).

Shown: the BEV label raster (drivable area, walkways, crosswalks, lane paint) when the batch carries
it, LiDAR points, every agent's past (target blue, ego green, others grey, each kind in the legend),
the target's ground-truth future (black dashed), each mode (colour and width by probability) with its
probability in the legend beside the map, most probable first, and the goal candidates (stars).
Layout and frames: :mod:`bevtraj.viz.draw`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from matplotlib.axes import Axes

from bevtraj.conventions import BEV_RANGE_M
from bevtraj.data.schema import Batch
from bevtraj.prediction import Prediction
from bevtraj.viz.bev_image import label_image
from bevtraj.viz.draw import (
    DrawnModes,
    bev_axes,
    draw_goals,
    draw_ground_truth,
    draw_histories,
    draw_image,
    draw_lidar,
    draw_modes,
    legend_beside,
    new_figure,
    save,
    to_ego,
)

__all__ = ["draw_prediction", "label_image", "plot_many", "plot_predictions"]


def draw_prediction(
    ax: Axes,
    batch: Batch,
    index: int,
    pred: Prediction,
    title: str = "",
    range_m: float = BEV_RANGE_M,
) -> DrawnModes:
    """Draw sample ``index`` of ``batch`` and its prediction on ``ax`` (see the module docstring).

    Args:
        ax: The axes.
        batch: The batch (targets in slot 0).
        index: Which sample.
        pred: Prediction of the whole batch (trajs (B, K, T, 5), probs (B, K), goals (B, K, 2) or None).
        title: Axes title (default: the sample id).
        range_m: Half extent of the shown BEV (metres).

    Returns:
        The modes as drawn (ego frame, legend order).
    """
    labels = None if batch.bev_labels is None else label_image(batch.bev_labels[index].cpu().numpy())
    draw_image(ax, labels, range_m)
    draw_lidar(ax, batch, index)
    draw_histories(ax, batch, index)
    draw_ground_truth(ax, batch, index)
    probs = pred.probs[index].detach().float().cpu().numpy()
    drawn = draw_modes(ax, to_ego(batch, index, pred.trajs[index, :, :, :2]), probs)
    if pred.goals is not None:
        draw_goals(ax, to_ego(batch, index, pred.goals[index]), label="goals")
    bev_axes(ax, range_m, title or (batch.sample_ids[index] if batch.sample_ids else ""))
    legend_beside(ax)
    return drawn


def plot_predictions(
    batch: Batch,
    index: int,
    predictions: Mapping[str, Prediction],
    path: str | Path,
    range_m: float = BEV_RANGE_M,
) -> Path:
    """One PNG with a panel per model for sample ``index`` of ``batch``.

    Args:
        batch: The batch (targets in slot 0).
        index: Which sample.
        predictions: Model name -> its prediction of the whole batch.
        path: Output PNG.
        range_m: Half extent of the shown BEV (metres).

    Returns:
        The written path.
    """
    if not predictions:
        raise ValueError("plot_predictions needs at least one prediction")
    fig, axes = new_figure(1, len(predictions), panel=(6.6, 5.0))
    sid = batch.sample_ids[index] if batch.sample_ids else str(index)
    for ax, (name, pred) in zip(axes[0], predictions.items(), strict=True):
        draw_prediction(ax, batch, index, pred, title=f"{name} | {sid}", range_m=range_m)
    return save(fig, path, dpi=100)


def plot_many(
    batch: Batch,
    predictions: Mapping[str, Prediction],
    folder: str | Path,
    indices: Sequence[int],
    prefix: str = "prediction",
    range_m: float = BEV_RANGE_M,
) -> list[Path]:
    """:func:`plot_predictions` for several samples of a batch; returns the PNG paths."""
    return [
        plot_predictions(batch, i, predictions, Path(folder) / f"{prefix}_{n:02d}.png", range_m)
        for n, i in enumerate(indices)
    ]
