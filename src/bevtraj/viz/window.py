"""One window explained (paper Figs. 5-8): what BEVTraj sees, where it looks, what it proposes.

Four panels, ego frame (:mod:`bevtraj.viz.draw`):

(a) the BEV feature map reduced to RGB (its first three principal components over the channels,
    :func:`bevtraj.viz.bev_image.pca_rgb`), with the target's history, the ground truth and the
    most probable mode;
(b) the prediction over the label raster (when the batch has one): every agent's history, the ground
    truth, every mode with its probability in the legend, the SGCP goals;
(c) where the scene encoder's BEV Deformable Aggregation and the decoder's SGCP aggregation sample
    the BEV (their last layers), with the aggregated tokens' positions;
(d) where ITP samples around each goal, and where each ITR layer samples along the most probable
    mode, with that mode after ITP and after every ITR layer (the refinement), zoomed on them.

A model without BEV (trajectory-only) has no sampling locations: (a), (c) and (d) say so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import torch
from matplotlib import patheffects
from matplotlib.axes import Axes

from bevtraj.conventions import BEV_RANGE_M
from bevtraj.data.schema import Batch
from bevtraj.prediction import Prediction, PredictionAux, SamplingLocations
from bevtraj.viz.bev_image import label_image, pca_components, pca_rgb
from bevtraj.viz.draw import (
    DrawnModes,
    bev_axes,
    draw_goals,
    draw_ground_truth,
    draw_histories,
    draw_image,
    draw_modes,
    legend_beside,
    new_figure,
    plot_xy,
    save,
    to_ego,
)

MAX_DOTS = 20_000
"""Sampling points drawn per stage at most (evenly thinned beyond)."""


@dataclass(frozen=True)
class WindowPicture:
    """What :func:`plot_window` drew.

    Attributes:
        path: The PNG.
        bev_rgb: (H, W, 3) PCA image of the BEV features, or None without BEV.
        explained: (3,) variance fractions of the three components (zeros without BEV).
        modes: The modes of panel (b) (ego frame, legend order).
        goals: (K, 2) ego-frame SGCP goals, or None.
        locations: Stage -> (M, 2) ego-frame sampling points as drawn (``encoder_bda``,
            ``sgcp_bda``, ``itp``, ``itr_<l>`` for ITR layer l of the most probable mode).
        refinement: Stage -> (T, 2) ego-frame most probable mode after ITP (``itp``) and each ITR
            layer (``itr_<l>``).
    """

    path: Path
    bev_rgb: np.ndarray | None
    explained: np.ndarray
    modes: DrawnModes
    goals: np.ndarray | None
    locations: dict[str, np.ndarray] = field(default_factory=dict)
    refinement: dict[str, np.ndarray] = field(default_factory=dict)


def sample_bev(bev: torch.Tensor | np.ndarray | None, batch: Batch, index: int) -> np.ndarray | None:
    """The (C, H, W) BEV features of sample ``index``: ``bev`` ((B, C, H, W) or (C, H, W)), else
    ``batch.bev_features``, else None."""
    if bev is None:
        bev = batch.bev_features
    if bev is None:
        return None
    array = torch.as_tensor(bev).detach().float().cpu().numpy()
    return array[index] if array.ndim == 4 else array


def _points(value: Any, index: int, *rows: int) -> np.ndarray:
    """Sample ``index`` (then ``rows``) of a (B, ..., 2) location tensor, flattened to (M, 2)."""
    if value is None:
        return np.zeros((0, 2))
    t = value[index]
    for r in rows:
        t = t[r]
    return torch.as_tensor(t).detach().double().cpu().reshape(-1, 2).numpy()


def _last(layers: list[torch.Tensor]) -> torch.Tensor | None:
    return layers[-1] if layers else None


def zoom(ax: Axes, point_sets: list[np.ndarray], range_m: float, min_half_m: float = 15.0) -> None:
    """Limit ``ax`` to a square around the given ego-frame point sets (with a margin), inside the BEV."""
    pts = np.concatenate([p.reshape(-1, 2) for p in point_sets if p.size]) if point_sets else np.zeros((0, 2))
    if not len(pts):
        return
    h, v = plot_xy(pts)
    ch, cv = (h.min() + h.max()) / 2, (v.min() + v.max()) / 2
    half = min(range_m, max(min_half_m, 0.6 * max(np.ptp(h), np.ptp(v))))
    ch, cv = (float(np.clip(x, -range_m + half, range_m - half)) for x in (ch, cv))
    ax.set_xlim(ch - half, ch + half)
    ax.set_ylim(cv - half, cv + half)


def faded_grey(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) -> a light grey version (luminance in [0.55, 1]), under coloured sampling points."""
    grey = rgb @ np.array([0.299, 0.587, 0.114])
    return np.repeat((0.55 + 0.45 * grey)[..., None], 3, axis=-1)


def _dots(ax: Axes, pts: np.ndarray, colour: Any, label: str, size: float = 6.0) -> np.ndarray:
    if len(pts) > MAX_DOTS:
        pts = pts[:: len(pts) // MAX_DOTS + 1]
    if len(pts):
        h, v = plot_xy(pts)
        ax.scatter(h, v, s=size, color=colour, alpha=0.8, linewidths=0, zorder=4, label=label)
    return pts


def plot_window(
    batch: Batch,
    index: int,
    pred: Prediction,
    path: str | Path,
    *,
    bev: torch.Tensor | np.ndarray | None = None,
    range_m: float = BEV_RANGE_M,
    title: str = "",
) -> WindowPicture:
    """Draw the four-panel explanation of sample ``index`` (see the module docstring).

    Args:
        batch: The batch (targets in slot 0).
        index: Which sample.
        pred: BEVTraj's prediction of the batch with its aux (``locations``, ``layer_trajs``,
            ``sgcp_token_positions``, ``encoder_bda_positions``): trajs (B, K, T, 5), probs (B, K).
        path: Output PNG.
        bev: The BEV features the model read, (B, C, H, W) or this sample's (C, H, W) (e.g.
            ``predictor.bev(batch)``); default ``batch.bev_features``.
        range_m: Half extent of the BEV (metres).
        title: Figure title (default: the sample id).

    Returns:
        The :class:`WindowPicture` (the arrays drawn).
    """
    features = sample_bev(bev, batch, index)
    bev_rgb = None if features is None else pca_rgb(features)
    explained = np.zeros(3) if features is None else pca_components(features, 3)[1]
    labels = None if batch.bev_labels is None else label_image(batch.bev_labels[index].cpu().numpy())
    probs = pred.probs[index].detach().float().cpu().numpy()
    trajs = to_ego(batch, index, pred.trajs[index, :, :, :2])
    best = int(np.argmax(probs))

    fig, axes = new_figure(2, 2, panel=(6.4, 5.0))
    (a, b), (c, d) = axes
    fig.suptitle(title or (batch.sample_ids[index] if batch.sample_ids else str(index)), fontsize=10)
    _bev_panel(a, batch, index, bev_rgb, explained, trajs[best], float(probs[best]), best, range_m)
    modes, goals = _modes_panel(
        b, batch, index, pred, labels if labels is not None else bev_rgb, trajs, probs, range_m
    )
    faded = None if bev_rgb is None else faded_grey(bev_rgb)
    aux = pred.aux if pred.aux is not None else PredictionAux()
    drawn = _aggregation_panel(c, batch, index, aux, faded, range_m)
    decoder, refinement = _decoder_panel(d, batch, index, aux, faded, best, trajs[best], range_m)
    drawn.update(decoder)
    out = save(fig, path, dpi=90)
    return WindowPicture(out, bev_rgb, explained, modes, goals, drawn, refinement)


def _bev_panel(
    ax: Axes,
    batch: Batch,
    index: int,
    bev_rgb: np.ndarray | None,
    explained: np.ndarray,
    best_traj: np.ndarray,
    best_prob: float,
    best: int,
    range_m: float,
) -> None:
    """(a) the BEV as RGB, the target's history, the ground truth and the most probable mode."""
    draw_image(ax, bev_rgb, range_m)
    draw_histories(ax, batch, index)
    draw_ground_truth(ax, batch, index)
    h, v = plot_xy(best_traj)
    outline = [patheffects.withStroke(linewidth=3.6, foreground="black")]
    ax.plot(
        h,
        v,
        color="white",
        lw=2.0,
        zorder=5,
        path_effects=outline,
        label=f"mode {best} (p = {best_prob:.2f})",
    )
    what = (
        "no BEV (trajectory-only model)"
        if bev_rgb is None
        else f"BEV features, 3 principal components as RGB ({100 * explained.sum():.0f}% of the variance)"
    )
    bev_axes(ax, range_m, f"(a) {what}")
    legend_beside(ax)


def _modes_panel(
    ax: Axes,
    batch: Batch,
    index: int,
    pred: Prediction,
    background: np.ndarray | None,
    trajs: np.ndarray,
    probs: np.ndarray,
    range_m: float,
) -> tuple[DrawnModes, np.ndarray | None]:
    """(b) every mode with its probability in the legend, the SGCP goals, over the labels."""
    draw_image(ax, background, range_m)
    draw_histories(ax, batch, index)
    draw_ground_truth(ax, batch, index)
    modes = draw_modes(ax, trajs, probs)
    goals = None if pred.goals is None else draw_goals(ax, to_ego(batch, index, pred.goals[index]))
    over = " over the label raster" if batch.bev_labels is not None else ""
    bev_axes(ax, range_m, f"(b) modes and SGCP goals{over}")
    legend_beside(ax)
    return modes, goals


def _aggregation_panel(
    ax: Axes, batch: Batch, index: int, aux: PredictionAux, background: np.ndarray | None, range_m: float
) -> dict[str, np.ndarray]:
    """(c) the last-layer sampling points of the encoder's BDA and SGCP's BDA, and their tokens."""
    locations = aux.locations if aux.locations is not None else SamplingLocations()
    draw_image(ax, background, range_m)
    draw_histories(ax, batch, index)
    drawn = {
        "encoder_bda": _dots(
            ax, _points(_last(locations.encoder_bda), index), "tab:cyan", "encoder BDA samples"
        ),
        "sgcp_bda": _dots(ax, _points(_last(locations.sgcp_bda), index), "tab:orange", "SGCP BDA samples"),
    }
    for tokens, marker, colour, label in (
        (aux.encoder_bda_positions, "x", "tab:blue", "encoder BDA tokens"),
        (aux.sgcp_token_positions, "+", "tab:red", "SGCP BDA tokens"),
    ):
        if tokens is not None:
            h, v = plot_xy(to_ego(batch, index, tokens[index]))
            ax.scatter(h, v, marker=marker, s=16, color=colour, linewidths=0.8, zorder=6, label=label)
    empty = not (len(drawn["encoder_bda"]) or len(drawn["sgcp_bda"]))
    bev_axes(
        ax, range_m, "(c) BEV aggregation: where BDA and SGCP sample" + (" (none: no BEV)" if empty else "")
    )
    legend_beside(ax)
    return drawn


def _decoder_panel(
    ax: Axes,
    batch: Batch,
    index: int,
    aux: PredictionAux,
    background: np.ndarray | None,
    best: int,
    best_traj: np.ndarray,
    range_m: float,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(d) ITP's sampling around every goal, each ITR layer's along the most probable mode (any
    tokens-per-step T'), and that mode after ITP and after each ITR layer; zoomed on them."""
    locations = aux.locations if aux.locations is not None else SamplingLocations()
    draw_image(ax, background, range_m)
    draw_histories(ax, batch, index)
    drawn = {"itp": _dots(ax, _points(locations.itp, index), "tab:purple", "ITP samples, all modes")}
    itr_layers = locations.itr
    cmap = matplotlib.colormaps["viridis"]
    for layer, value in enumerate(itr_layers):
        colour = cmap(0.15 + 0.75 * layer / max(len(itr_layers) - 1, 1))
        drawn[f"itr_{layer + 1}"] = _dots(
            ax, _points(value, index, best), colour, f"ITR {layer + 1} samples, mode {best}"
        )
    refinement: dict[str, np.ndarray] = {}
    layer_trajs = aux.layer_trajs
    if layer_trajs is not None:
        for stage, traj in enumerate(layer_trajs):
            name = "itp" if stage == 0 else f"itr_{stage}"
            refinement[name] = to_ego(batch, index, traj[index, best, :, :2])
            h, v = plot_xy(refinement[name])
            shade = 0.25 + 0.6 * stage / max(len(layer_trajs) - 1, 1)
            label = f"mode {best} after {name.upper().replace('_', ' ')}"
            ax.plot(h, v, color=(1.0 - shade, 0.1, shade), lw=1.4, zorder=7, label=label)
    gt = draw_ground_truth(ax, batch, index)
    none = "" if drawn["itp"].size else " (none: no BEV)"
    bev_axes(ax, range_m, f"(d) ITP and ITR: where the decoder samples{none}")
    zoom(ax, [*drawn.values(), *refinement.values(), gt, best_traj], range_m)
    legend_beside(ax)
    return drawn, refinement
