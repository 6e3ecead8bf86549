"""Drawing pieces shared by every picture: figures, the BEV frame, tracks, modes with probabilities.

Pictures are in the ego (BEV) frame at "now", drawn with forward (ego +x) up and left (ego +y) on
the left: a point (x, y) is plotted at (-y, x). Figures are matplotlib ``Figure`` objects with an
Agg canvas (no pyplot: no global state, no display needed) and constrained layout, so legends
placed beside an axes never overlap the drawing. Every ``draw_*`` function returns the arrays it
drew, so tests can check the picture's content without reading pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np
import torch
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from bevtraj.data.schema import Batch
from bevtraj.geometry import se2_apply
from bevtraj.viz.bev_image import BACKGROUND

TARGET_COLOUR = "tab:blue"
EGO_COLOUR = "tab:green"
OTHER_COLOUR = "0.25"
GOAL_COLOUR = "tab:red"


def new_figure(rows: int, cols: int, panel: tuple[float, float] = (5.0, 5.0)) -> tuple[Figure, np.ndarray]:
    """A figure of rows x cols panels (constrained layout) and its (rows, cols) array of axes."""
    fig = Figure(figsize=(panel[0] * cols, panel[1] * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def save(fig: Figure, path: str | Path, dpi: int = 100) -> Path:
    """Write ``fig`` as a PNG (folders created) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def plot_xy(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ego (..., 2) points -> the plot's (horizontal, vertical) = (-y, x)."""
    return -points[..., 1], points[..., 0]


def to_ego(batch: Batch, index: int, points: torch.Tensor | np.ndarray) -> np.ndarray:
    """(..., 2) target-frame points of sample ``index`` -> ego-frame float64 numpy."""
    pts = torch.as_tensor(points).detach().double().cpu()
    pose = batch.target_to_ego[index : index + 1].detach().double().cpu()
    return se2_apply(pose, pts.reshape(1, -1, 2)).reshape(pts.shape).numpy()


def bev_axes(ax: Axes, range_m: float, title: str = "") -> None:
    """Square ego-frame axes over [-range_m, range_m], labelled, titled."""
    ax.set_xlim(-range_m, range_m)
    ax.set_ylim(-range_m, range_m)
    ax.set_aspect("equal")
    ax.set_xlabel("-y (m, right)", fontsize=8)
    ax.set_ylabel("x (m, forward)", fontsize=8)
    ax.tick_params(labelsize=7)
    if title:
        ax.set_title(title, fontsize=9)


def draw_image(ax: Axes, rgb: np.ndarray | None, range_m: float) -> None:
    """A BEV raster (H, W, 3) under the plot (the plain background colour when None)."""
    if rgb is None:
        ax.set_facecolor(BACKGROUND)
        return
    ax.imshow(rgb, extent=(-range_m, range_m, -range_m, range_m), origin="upper", zorder=0)


def draw_lidar(ax: Axes, batch: Batch, index: int, max_points: int = 4000) -> np.ndarray:
    """The sample's LiDAR points (ego frame) as light dots; returns the (M, 2) points drawn."""
    if batch.lidar is None:
        return np.zeros((0, 2))
    mask = (
        batch.lidar_mask[index]
        if batch.lidar_mask is not None
        else torch.ones(batch.lidar.shape[1], dtype=torch.bool)
    )
    pts = batch.lidar[index][mask].cpu().numpy()[:, :2]
    if len(pts) > max_points:  # a readable, light picture
        pts = pts[:: len(pts) // max_points + 1]
    h, v = plot_xy(pts)
    ax.scatter(h, v, s=0.3, c="0.35", alpha=0.5, linewidths=0, zorder=1)
    return pts


def draw_histories(ax: Axes, batch: Batch, index: int) -> dict[int, np.ndarray]:
    """Every agent's past (ego frame): the target blue, the ego green, the others grey; one legend
    entry per kind ("target history", "ego history", "other agents' history").

    Returns:
        Slot -> its (t_valid, 2) drawn ego-frame past.
    """
    mask = batch.agent_mask[index]
    past = batch.agents_past[index, :, :, :2]
    valid = batch.agents_past_valid[index]
    ego_slot = int(batch.ego_slot[index])
    drawn: dict[int, np.ndarray] = {}
    labelled: set[str] = set()
    for slot in torch.nonzero(mask).flatten().tolist():
        track = to_ego(batch, index, past[slot][valid[slot]])
        if len(track) == 0:
            continue
        kind = (
            "target history"
            if slot == 0
            else ("ego history" if slot == ego_slot else "other agents' history")
        )
        colour = {"target history": TARGET_COLOUR, "ego history": EGO_COLOUR}.get(kind, OTHER_COLOUR)
        h, v = plot_xy(track)
        label = None if kind in labelled else kind
        labelled.add(kind)
        ax.plot(h, v, color=colour, lw=2.0 if slot == 0 else 1.0, zorder=3, label=label)
        ax.scatter(h[-1:], v[-1:], color=colour, s=14 if slot == 0 else 6, zorder=4)
        drawn[slot] = track
    return drawn


def draw_ground_truth(ax: Axes, batch: Batch, index: int) -> np.ndarray:
    """The target's valid future (ego frame), black dashed, legend "ground truth"; returns it (T_valid, 2)."""
    ok = batch.agents_future_valid[index, 0]
    gt = to_ego(batch, index, batch.agents_future[index, 0, :, :2][ok])
    if len(gt):
        h, v = plot_xy(gt)
        ax.plot(h, v, "k--", lw=1.6, zorder=6, label="ground truth")
    return gt


@dataclass(frozen=True)
class DrawnModes:
    """The modes as drawn.

    Attributes:
        order: (K,) mode indices, most probable first (the legend's order).
        probs: (K,) probabilities in model order.
        trajs: (K, T, 2) ego-frame means in model order.
        labels: Legend label of each mode, in ``order``.
    """

    order: np.ndarray
    probs: np.ndarray
    trajs: np.ndarray
    labels: list[str]


def draw_modes(ax: Axes, trajs: np.ndarray, probs: np.ndarray, lw: float = 3.0) -> DrawnModes:
    """K ego-frame modes (K, T, 2), coloured and sized by probability, each with a legend entry
    ``"mode k: p = 0.xx"`` (most probable first), so no probability is written over the map."""
    order = np.argsort(-probs, kind="stable")
    cmap = matplotlib.colormaps["plasma"]
    top = max(float(probs.max()), 1e-9)
    labels = []
    for rank, k in enumerate(order):
        colour = cmap(0.1 + 0.75 * (1.0 - rank / max(len(order) - 1, 1)))
        label = f"mode {k}: p = {probs[k]:.2f}"
        h, v = plot_xy(trajs[k])
        ax.plot(
            h,
            v,
            color=colour,
            lw=0.8 + lw * probs[k] / top,
            alpha=0.9,
            zorder=5 + (len(order) - rank) / len(order),
            label=label,
        )
        ax.scatter(h[-1:], v[-1:], color=colour, s=10, zorder=5.5)
        labels.append(label)
    return DrawnModes(order=order, probs=probs, trajs=trajs, labels=labels)


def draw_goals(ax: Axes, goals: np.ndarray, label: str = "SGCP goals") -> np.ndarray:
    """(K, 2) ego-frame goals as red stars with one legend entry; returns them."""
    h, v = plot_xy(goals)
    ax.scatter(h, v, marker="*", s=70, c=GOAL_COLOUR, edgecolors="k", linewidths=0.4, zorder=8, label=label)
    return goals


def legend_beside(ax: Axes, fontsize: int = 7) -> None:
    """The axes' legend outside it, on the right (constrained layout makes room for it)."""
    ax.legend(
        loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=fontsize, frameon=False, borderaxespad=0.0
    )
