"""The pictures of ``bevtraj pretrain``: the learning curves and one sample's predicted BEV map.

The segmentation model is run by :func:`bevtraj.train.pretrain.predict_first_sample`; here it is
only drawn. matplotlib is imported on first use.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bevtraj.model.sensor_encoder.seg_head import CLASS_NAMES


def plot_history(history: list[dict[str, float]], path: str | Path) -> Path:
    """PNG of the training loss and the per-class validation IoU per epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [h["epoch"] for h in history]
    fig, (ax_loss, ax_iou) = plt.subplots(1, 2, figsize=(10, 4))
    ax_loss.plot(epochs, [h["train_loss"] for h in history], "o-", label="train")
    ax_loss.plot(epochs, [h["val_loss"] for h in history], "o-", label="val")
    ax_loss.set(xlabel="epoch", ylabel="loss", title="segmentation loss")
    ax_loss.legend()
    for name in (*CLASS_NAMES, "mean_iou"):
        ax_iou.plot(epochs, [h[f"val_{name}"] for h in history], "o-", label=name)
    ax_iou.set(xlabel="epoch", ylabel="IoU", title="validation IoU", ylim=(0, 1))
    ax_iou.legend()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_prediction(
    labels: np.ndarray, probs: np.ndarray, range_m: float, path: str | Path, threshold: float = 0.5
) -> Path:
    """PNG: per class, the label raster and the predicted probability (forward up).

    Args:
        labels: (C, H, W) label raster of one sample (as
            :func:`~bevtraj.train.pretrain.predict_first_sample` gives it).
        probs: (C, H, W) predicted probabilities on the same grid.
        range_m: Half-width of the BEV grid (the encoder's ``grid.range_m``).
        path: The PNG.
        threshold: Where the contour of the predicted area is drawn.

    Returns:
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(CLASS_NAMES), figsize=(3 * len(CLASS_NAMES), 6))
    r = range_m
    extent = (r, -r, -r, r)  # columns run y = +R -> -R, rows x = +R -> -R (BEVGrid layout)
    for c, name in enumerate(CLASS_NAMES):
        axes[0, c].imshow(labels[c], vmin=0, vmax=1, cmap="gray", extent=extent)
        axes[0, c].set_title(f"label: {name}")
        axes[1, c].imshow(probs[c], vmin=0, vmax=1, cmap="magma", extent=extent)
        axes[1, c].contour(
            probs[c] >= threshold, levels=[0.5], colors="c", linewidths=0.5, extent=(r, -r, r, -r)
        )
        axes[1, c].set_title(f"predicted: {name}")
    for ax in axes.ravel():
        ax.set(xlabel="y (m)", ylabel="x (m)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
