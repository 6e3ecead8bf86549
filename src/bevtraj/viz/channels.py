"""A page of BEV channels: each feature channel of one window as its own small image (paper Fig. 10).

Every channel is min-max scaled on its own (:func:`bevtraj.viz.bev_image.normalise_channels`), so
channels of very different magnitude are all readable; the title of each gives its range.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bevtraj.conventions import BEV_RANGE_M
from bevtraj.viz.bev_image import normalise_channels
from bevtraj.viz.draw import new_figure, save


@dataclass(frozen=True)
class ChannelsPicture:
    """What :func:`plot_channels` drew.

    Attributes:
        path: The PNG.
        channels: The channel indices shown, in order.
        images: (n, H, W) the shown channels scaled to [0, 1].
    """

    path: Path
    channels: list[int]
    images: np.ndarray


def plot_channels(
    features: np.ndarray,
    path: str | Path,
    *,
    channels: Sequence[int] | None = None,
    max_channels: int = 16,
    range_m: float = BEV_RANGE_M,
    title: str = "",
) -> ChannelsPicture:
    """Draw BEV channels of one window in a grid.

    Args:
        features: (C, H, W) BEV features (``predictor.bev(batch)[i]``).
        path: Output PNG.
        channels: Which channels (default: the first ``max_channels``).
        max_channels: How many by default.
        range_m: Half extent of the BEV (metres), for the axes.
        title: Figure title.

    Returns:
        The :class:`ChannelsPicture`.

    Raises:
        ValueError: Not a (C, H, W) array, or a channel index outside 0..C-1.
    """
    features = np.asarray(features, dtype=np.float64)
    if features.ndim != 3:
        raise ValueError(f"plot_channels needs a (C, H, W) feature map, got shape {features.shape}")
    chosen = (
        list(range(min(max_channels, features.shape[0]))) if channels is None else [int(c) for c in channels]
    )
    bad = [c for c in chosen if not 0 <= c < features.shape[0]]
    if bad or not chosen:
        raise ValueError(f"plot_channels: channels {bad or chosen} outside 0..{features.shape[0] - 1}")
    images = normalise_channels(features[chosen])
    cols = min(4, len(chosen))
    fig, axes = new_figure(math.ceil(len(chosen) / cols), cols, panel=(2.4, 2.5))
    extent = (-range_m, range_m, -range_m, range_m)
    for i, ax in enumerate(axes.flat):
        ax.set_axis_off()
        if i >= len(chosen):
            continue
        raw = features[chosen[i]]
        ax.imshow(images[i], extent=extent, origin="upper", cmap="magma", vmin=0.0, vmax=1.0)
        ax.set_title(f"channel {chosen[i]}  [{raw.min():.2g}, {raw.max():.2g}]", fontsize=7)
    fig.suptitle(
        title or f"BEV channels ({features.shape[0]} in all, each scaled to its own range)", fontsize=9
    )
    return ChannelsPicture(save(fig, path, dpi=90), chosen, images)
