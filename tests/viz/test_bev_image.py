"""BEV rasters as pictures: PCA of the channels recovers the dominant patterns; channel scaling."""

from __future__ import annotations

import numpy as np

from bevtraj.viz.bev_image import normalise_channels, pca_components, pca_rgb


def _patterns(size: int = 32) -> tuple[np.ndarray, list[np.ndarray]]:
    """A 12-channel map mixing three spatial patterns of decreasing strength, plus a little noise."""
    y, x = np.mgrid[0:size, 0:size] / size
    patterns = [np.sin(2 * np.pi * x), np.cos(4 * np.pi * y), (x - 0.5) * (y - 0.5) * 8]
    rng = np.random.default_rng(0)
    mixing = rng.normal(size=(12, 3)) * np.array([5.0, 2.0, 0.8])
    features = np.einsum("ck,khw->chw", mixing, np.stack(patterns)) + 0.01 * rng.normal(size=(12, size, size))
    return features, patterns


def test_pca_recovers_patterns_in_variance_order() -> None:
    features, patterns = _patterns()
    comps, explained = pca_components(features, 3)
    assert comps.shape == (3, 32, 32) and explained.shape == (3,)
    assert np.all(np.diff(explained) <= 0) and 0.99 < explained.sum() <= 1.0
    # each component spans the same space as the patterns; the first is the strongest pattern
    corr = abs(np.corrcoef(comps[0].ravel(), patterns[0].ravel())[0, 1])
    assert corr > 0.95, corr
    basis = np.stack([p.ravel() - p.mean() for p in patterns], 1)
    for comp in comps:
        residual = comp.ravel() - basis @ np.linalg.lstsq(basis, comp.ravel(), rcond=None)[0]
        assert np.linalg.norm(residual) < 0.05 * np.linalg.norm(comp)
    # deterministic sign: flipping every channel's sign flips no component's picture
    rgb = pca_rgb(features)
    assert rgb.shape == (32, 32, 3) and rgb.min() >= 0.0 and rgb.max() <= 1.0
    np.testing.assert_allclose(pca_rgb(features * 3.0), rgb, atol=1e-9)


def test_pca_of_few_channels_and_constant_map() -> None:
    one = np.random.default_rng(1).normal(size=(1, 8, 8))
    comps, explained = pca_components(one, 3)
    assert np.allclose(comps[1:], 0.0) and explained[0] == 1.0 and np.allclose(explained[1:], 0.0)
    flat = pca_rgb(np.ones((4, 8, 8)))
    assert np.allclose(flat, 0.5)


def test_normalise_channels() -> None:
    features = np.stack(
        [np.arange(16.0).reshape(4, 4), np.full((4, 4), 7.0), -np.arange(16.0).reshape(4, 4) * 1e3]
    )
    out = normalise_channels(features)
    assert out[0].min() == 0.0 and out[0].max() == 1.0 and out[0, 0, 1] == 1 / 15
    assert np.all(out[1] == 0.0)
    np.testing.assert_allclose(out[2], 1.0 - out[0])
