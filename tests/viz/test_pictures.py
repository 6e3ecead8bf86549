"""The explanatory pictures: PNGs are written and draw exactly the model's own outputs."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import bevtraj
from bevtraj.data.schema import Scene
from bevtraj.viz.bev_image import pca_rgb
from bevtraj.viz.channels import plot_channels
from bevtraj.viz.draw import to_ego
from bevtraj.viz.predictions import plot_predictions
from bevtraj.viz.window import plot_window
from bevtraj.viz.worlds import plot_worlds

PNG = b"\x89PNG\r\n\x1a\n"


def assert_png(path: Path, min_bytes: int = 20_000) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG and len(data) > min_bytes, (path, len(data))


@pytest.mark.parametrize("steps_per_token", [1, 5])
def test_window_picture_draws_the_sampling_locations(
    make_checkpoint: Callable[..., Path], toy_scene: Scene, tmp_path: Path, steps_per_token: int
) -> None:
    predictor = bevtraj.load(
        make_checkpoint("sensor.mode=lidar", f"model.decoder.steps_per_token={steps_per_token}")
    )
    batch = predictor.scene_batch(toy_scene, 40, agents=["car1", "car2"])
    pred = predictor.predict(batch)
    bev = predictor.bev(batch)
    assert bev is not None
    pic = plot_window(batch, 1, pred, tmp_path / "w.png", bev=bev)
    assert_png(pic.path, 100_000)
    locations = pred.aux.locations
    assert locations is not None
    best = int(pred.probs[1].argmax())
    np.testing.assert_array_equal(
        pic.locations["encoder_bda"], locations.encoder_bda[-1][1].reshape(-1, 2).double().numpy()
    )
    np.testing.assert_array_equal(
        pic.locations["sgcp_bda"], locations.sgcp_bda[-1][1].reshape(-1, 2).double().numpy()
    )
    np.testing.assert_array_equal(pic.locations["itp"], locations.itp[1].reshape(-1, 2).double().numpy())
    tokens = 60 // steps_per_token
    heads, points = predictor.config.model.decoder.num_heads, predictor.config.model.decoder.num_points
    for layer, value in enumerate(locations.itr):
        assert value.shape[2] == tokens
        assert pic.locations[f"itr_{layer + 1}"].shape == (tokens * heads * points, 2)
        np.testing.assert_array_equal(
            pic.locations[f"itr_{layer + 1}"], value[1, best].reshape(-1, 2).double().numpy()
        )
    # the refinement panel shows the most probable mode after ITP and after every ITR layer
    layers = pred.aux.layer_trajs
    assert isinstance(layers, list) and list(pic.refinement) == ["itp"] + [
        f"itr_{i}" for i in range(1, len(layers))
    ]
    np.testing.assert_allclose(
        pic.refinement[f"itr_{len(layers) - 1}"], pred.trajs_ego[1, best].numpy(), atol=1e-5
    )
    np.testing.assert_allclose(pic.bev_rgb, pca_rgb(bev[1].numpy()))
    # every mode in the legend, most probable first, with a readable probability
    probs = pred.probs[1].numpy()
    assert list(pic.modes.order) == list(np.argsort(-probs, kind="stable"))
    assert pic.modes.labels[0] == f"mode {best}: p = {probs[best]:.2f}" and len(pic.modes.labels) == len(
        probs
    )
    np.testing.assert_allclose(pic.goals, to_ego(batch, 1, pred.goals[1]))


def test_window_picture_without_bev(
    make_checkpoint: Callable[..., Path], toy_scene: Scene, tmp_path: Path
) -> None:
    predictor = bevtraj.load(make_checkpoint("model.use_bev=false"))
    batch = predictor.scene_batch(toy_scene, 40, agents=["car1"])
    pic = plot_window(batch, 0, predictor.predict(batch), tmp_path / "w.png", bev=predictor.bev(batch))
    assert_png(pic.path)
    assert pic.bev_rgb is None and all(v.size == 0 for v in pic.locations.values())


def test_scene_picture_draws_the_joint_worlds(
    make_checkpoint: Callable[..., Path], toy_scene: Scene, tmp_path: Path
) -> None:
    predictor = bevtraj.load(make_checkpoint("model.use_bev=false"))
    batch = predictor.scene_batch(toy_scene, 40)
    pred = predictor.predict(batch)
    pic = plot_worlds(batch, pred, tmp_path / "worlds.png")
    assert_png(pic.path, 50_000)
    worlds = pic.worlds
    a, k = pred.trajs.shape[:2]
    assert worlds.trajs.shape == (a, min(6, k), 60, 2)
    for agent in range(a):
        assert len(set(worlds.modes[agent].tolist())) == worlds.modes.shape[1]  # distinct modes per agent
        for w in range(worlds.modes.shape[1]):
            # the drawn world trajectory is that agent's chosen mode, in the ego frame of the step
            np.testing.assert_allclose(
                worlds.trajs[agent, w], pred.trajs_ego[agent, worlds.modes[agent, w]].numpy(), atol=1e-9
            )
    np.testing.assert_allclose(worlds.probs.sum(), 1.0)
    batch.time_indices = [40] * (batch.batch_size - 1) + [41]
    with pytest.raises(ValueError, match="one scene step"):
        plot_worlds(batch, pred, tmp_path / "bad.png")


def test_channels_page(tmp_path: Path) -> None:
    features = np.random.default_rng(0).normal(size=(20, 16, 16)) * np.arange(1, 21)[:, None, None]
    pic = plot_channels(features, tmp_path / "c.png")
    assert_png(pic.path)
    assert pic.channels == list(range(16)) and pic.images.shape == (16, 16, 16)
    assert np.allclose(pic.images.reshape(16, -1).min(1), 0.0) and np.allclose(
        pic.images.reshape(16, -1).max(1), 1.0
    )
    chosen = plot_channels(features, tmp_path / "c2.png", channels=[19, 3])
    np.testing.assert_allclose(chosen.images[0], (features[19] - features[19].min()) / np.ptp(features[19]))
    with pytest.raises(ValueError, match=r"outside 0\.\.19"):
        plot_channels(features, tmp_path / "c3.png", channels=[20])


def test_demo_plot_has_a_legend_for_histories_and_probabilities(
    make_checkpoint: Callable[..., Path], toy_scene: Scene, tmp_path: Path
) -> None:
    from bevtraj.viz.draw import new_figure
    from bevtraj.viz.predictions import draw_prediction

    predictor = bevtraj.load(make_checkpoint("model.use_bev=false"))
    batch = predictor.scene_batch(toy_scene, 40, agents=["car1", "ego"])
    pred = predictor.predict(batch)
    assert_png(plot_predictions(batch, 0, {"a": pred, "b": pred}, tmp_path / "p.png"))
    _, axes = new_figure(1, 1)
    ax = axes[0, 0]
    drawn = draw_prediction(ax, batch, 0, pred)
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"target history", "ego history", "other agents' history", "ground truth", "goals"} <= set(legend)
    assert [t for t in legend if t.startswith("mode ")] == drawn.labels
    assert not ax.texts  # no probability written over the map
