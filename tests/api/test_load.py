"""``bevtraj.load``: predict(batch) and predict_scene(scene, t) in the target, world and ego frames."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch

import bevtraj
from bevtraj.data.collate import collate_samples
from bevtraj.data.schema import DataError, Scene, Window
from bevtraj.data.windows import make_sample
from bevtraj.geometry import SE2
from bevtraj.train.checkpoint import CheckpointError

VALID_AT_40 = ["ego", "car1", "car2", "car3", "walker"]  # "late" appears at step 50


def _pose(scene: Scene, agent: str, t: int) -> SE2:
    row = scene.agent_ids.index(agent)
    return SE2(
        float(scene.positions[row, t, 0]), float(scene.positions[row, t, 1]), float(scene.headings[row, t])
    )


def test_predict_scene_frames(make_checkpoint: Callable[..., Path], toy_scene: Scene) -> None:
    predictor = bevtraj.load(make_checkpoint("model.use_bev=false"))
    pred = predictor.predict_scene(toy_scene, 40)
    k = predictor.config.model.num_modes
    assert pred.target_ids == VALID_AT_40
    assert pred.sample_ids == [f"toy/40/{a}" for a in VALID_AT_40]
    assert pred.trajs.shape == (5, k, 60, 5) and pred.trajs_world.shape == (5, k, 60, 2)
    np.testing.assert_allclose(pred.probs.sum(1).numpy(), 1.0, atol=1e-6)
    ego = _pose(toy_scene, "ego", 40)
    for i, agent in enumerate(pred.target_ids):
        # independent numpy transforms from the scene's own poses
        pose = _pose(toy_scene, agent, 40)
        means = pred.trajs[i, ..., :2].double().numpy()
        np.testing.assert_allclose(pred.trajs_world[i].numpy(), pose.apply_points(means), atol=1e-6)
        np.testing.assert_allclose(
            pred.goals_world[i].numpy(), pose.apply_points(pred.goals_target[i].double().numpy()), atol=1e-6
        )
        # the ego frame comes from the batch's target_to_ego, which the contract stores as float32
        np.testing.assert_allclose(
            pred.trajs_ego[i].numpy(), ego.inverse().apply_points(pred.trajs_world[i].numpy()), atol=1e-4
        )


def test_predict_scene_is_predict_of_its_windows(
    make_checkpoint: Callable[..., Path], toy_scene: Scene
) -> None:
    predictor = bevtraj.load(make_checkpoint("model.use_bev=false"))
    whole = predictor.predict_scene(toy_scene, 40, agents=["car2", "ego", "walker"])
    assert whole.target_ids == ["car2", "ego", "walker"]
    rows = [toy_scene.agent_ids.index(a) for a in whole.target_ids]
    samples = [
        make_sample(toy_scene, Window("toy", 40, r), max_agents=predictor.config.data.max_agents)
        for r in rows
    ]
    by_hand = predictor.predict(collate_samples(samples))
    torch.testing.assert_close(whole.trajs, by_hand.trajs)
    torch.testing.assert_close(whole.trajs_world, by_hand.trajs_world)
    chunked = predictor.predict_scene(toy_scene, 40, agents=["car2", "ego", "walker"], batch_size=2)
    torch.testing.assert_close(chunked.trajs, whole.trajs)
    torch.testing.assert_close(chunked.probs, whole.probs)
    assert chunked.target_ids == whole.target_ids
    layers = chunked.aux.layer_trajs
    assert isinstance(layers, list) and all(t.shape[0] == 3 for t in layers)
    torch.testing.assert_close(layers[-1], whole.trajs)


@pytest.mark.parametrize(
    ("time_index", "agents", "message"),
    [
        (10, None, "time index 10 has no full history"),
        (80, None, "outside the scene"),
        (40, ["late"], "agent 'late' is not valid at time index 40"),
        (40, ["nobody"], "no agent 'nobody'"),
    ],
)
def test_predict_scene_bad_input_is_one_line(
    make_checkpoint: Callable[..., Path],
    toy_scene: Scene,
    time_index: int,
    agents: list[str] | None,
    message: str,
) -> None:
    predictor = bevtraj.load(make_checkpoint("model.use_bev=false"))
    with pytest.raises(DataError, match=message) as info:
        predictor.predict_scene(toy_scene, time_index, agents)
    assert "\n" not in str(info.value) and "'toy'" in str(info.value)


def test_sensor_and_label_checkpoints(make_checkpoint: Callable[..., Path], toy_scene: Scene) -> None:
    lidar = bevtraj.load(make_checkpoint("sensor.mode=lidar"))
    assert lidar.uses_sensors
    pred = lidar.predict_scene(toy_scene, 40, agents=["car1"])
    assert torch.isfinite(pred.trajs).all()
    batch = lidar.scene_batch(toy_scene, 40, agents=["car1"])
    bev = lidar.bev(batch)
    assert bev is not None and bev.shape == (1, lidar.config.model.bev_channels, 64, 64)
    with pytest.raises(
        DataError, match=r"no lidar at 'now', which this checkpoint reads .*steps that have them: \[40\]"
    ):
        lidar.predict_scene(toy_scene, 41)
    labels = bevtraj.load(make_checkpoint("sensor.mode=labels"))
    assert not labels.uses_sensors
    labels_bev = labels.bev(labels.scene_batch(toy_scene, 40, agents=["car1"]))
    assert labels_bev is not None
    torch.testing.assert_close(labels_bev[0], torch.from_numpy(toy_scene.bev_labels[40]).float())
    with pytest.raises(DataError, match="no bev_labels at 'now'"):
        labels.predict_scene(toy_scene, 45)
    precomputed = bevtraj.load(make_checkpoint("sensor.mode=precomputed"))
    with pytest.raises(DataError, match="bev_features="):
        precomputed.predict_scene(toy_scene, 40)
    feats = torch.rand(precomputed.config.model.bev_channels, 64, 64)
    out = precomputed.predict_scene(toy_scene, 40, bev_features=feats)
    assert out.trajs.shape[0] == len(VALID_AT_40)


def test_load_bad_file(tmp_path: Path) -> None:
    bad = tmp_path / "x.ckpt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"x\.ckpt"):
        bevtraj.load(bad)
    assert issubclass(CheckpointError, ValueError)


def test_written_checkpoint_reloads_the_same_model(toy_scene: Scene, tmp_path: Path) -> None:
    from bevtraj.train.checkpoint import write_model_checkpoint
    from bevtraj.train.config import load_config
    from bevtraj.train.module import build_model

    cfg = load_config("tiny", ["model.use_bev=false"])
    torch.manual_seed(3)
    model = build_model(cfg).eval()
    path = write_model_checkpoint(cfg, tmp_path / "m.ckpt", model=model)
    predictor = bevtraj.load(path)
    batch = predictor.scene_batch(toy_scene, 40)
    with torch.no_grad():
        expected = model(batch)
    torch.testing.assert_close(predictor.predict(batch).trajs, expected.trajs)
    assert predictor.global_step == 0 and predictor.config.model.use_bev is False


def test_top_mode_override_re_ranks_the_same_modes(
    make_checkpoint: Callable[..., Path], toy_scene: Scene
) -> None:
    from bevtraj.nn.top_mode import least_risk_mode

    ckpt = make_checkpoint("model.use_bev=false")
    default = bevtraj.load(ckpt)
    assert default.config.model.top_mode == "expected_fde"  # the tiny preset's
    by_prob = bevtraj.load(ckpt, top_mode="probability").predict_scene(toy_scene, 40)
    ranked = default.predict_scene(toy_scene, 40)
    torch.testing.assert_close(ranked.trajs, by_prob.trajs)  # the same weights, the same modes
    chosen = least_risk_mode(by_prob.trajs[:, :, -1, :2], by_prob.probs)
    assert torch.equal(ranked.probs.argmax(1), chosen)
    torch.testing.assert_close(ranked.probs.sort(1).values, by_prob.probs.sort(1).values)
    with pytest.raises(ValueError, match="top_mode"):
        bevtraj.load(ckpt, top_mode="median")
