"""BEV rasters as pictures: the label raster in map colours, feature maps reduced to RGB by PCA.

Both follow the BEV grid layout of :class:`bevtraj.geometry.BEVGrid`: row 0 is the far front
(ego +x = R), column 0 the far left (ego +y = R), so ``imshow(..., extent=(-R, R, -R, R),
origin="upper")`` puts them under plots drawn at (-y, x).
"""

from __future__ import annotations

import numpy as np

from bevtraj.conventions import BEVClass

LABEL_COLOURS = {
    BEVClass.DRIVABLE: (0.62, 0.62, 0.66),
    BEVClass.WALKWAY: (0.80, 0.72, 0.58),
    BEVClass.CROSSWALK: (0.95, 0.95, 0.95),
    BEVClass.LANE_DIVIDER: (0.95, 0.80, 0.20),
}
BACKGROUND = (0.90, 0.92, 0.88)


def label_image(labels: np.ndarray) -> np.ndarray:
    """(C, H, W) BEV label raster -> (H, W, 3) float RGB (later classes drawn over earlier ones)."""
    rgb = np.empty((*labels.shape[1:], 3))
    rgb[:] = BACKGROUND
    for cls in (BEVClass.DRIVABLE, BEVClass.WALKWAY, BEVClass.CROSSWALK, BEVClass.LANE_DIVIDER):
        if int(cls) < labels.shape[0]:
            rgb[labels[int(cls)] > 0] = LABEL_COLOURS[cls]
    return rgb


def pca_components(features: np.ndarray, count: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` leading principal components of a feature map's channels, per cell.

    Each cell is a C-vector; the components are the eigenvectors of the channel covariance over the
    cells, largest variance first, each signed so that its largest-magnitude loading is positive
    (deterministic). Channels beyond the available rank give zero components.

    Args:
        features: (C, H, W) feature map.
        count: Components to keep.

    Returns:
        (count, H, W) projections of the centred cells and (count,) explained-variance fractions.
    """
    c, h, w = features.shape
    cells = features.reshape(c, h * w).astype(np.float64)
    cells = cells - cells.mean(axis=1, keepdims=True)
    cov = cells @ cells.T / max(h * w - 1, 1)
    values, vectors = np.linalg.eigh(cov)
    order = np.argsort(values)[::-1][:count]
    vectors = vectors[:, order]
    signs = np.sign(vectors[np.abs(vectors).argmax(axis=0), np.arange(vectors.shape[1])])
    vectors = vectors * np.where(signs == 0, 1.0, signs)
    projections = np.zeros((count, h * w))
    projections[: vectors.shape[1]] = vectors.T @ cells
    total = float(values.clip(min=0).sum())
    explained = np.zeros(count)
    explained[: len(order)] = values[order].clip(min=0) / total if total > 0 else 0.0
    return projections.reshape(count, h, w), explained


def pca_rgb(features: np.ndarray, percentile: float = 1.0) -> np.ndarray:
    """(C, H, W) feature map -> (H, W, 3) RGB in [0, 1]: its first three principal components.

    Each component is stretched to [0, 1] between its ``percentile`` and ``100 - percentile``
    percentiles (a constant component is mid-grey).
    """
    comps, _ = pca_components(features, 3)
    rgb = np.empty((*features.shape[1:], 3))
    for i, comp in enumerate(comps):
        lo, hi = np.percentile(comp, [percentile, 100.0 - percentile])
        rgb[..., i] = 0.5 if hi - lo <= 1e-12 else np.clip((comp - lo) / (hi - lo), 0.0, 1.0)
    return rgb


def normalise_channels(features: np.ndarray) -> np.ndarray:
    """(C, H, W) -> the same with every channel min-max scaled to [0, 1] (a constant one to 0)."""
    flat = features.reshape(features.shape[0], -1).astype(np.float64)
    lo, hi = flat.min(axis=1, keepdims=True), flat.max(axis=1, keepdims=True)
    span = np.where(hi - lo > 1e-12, hi - lo, 1.0)
    return ((flat - lo) / span).reshape(features.shape)
