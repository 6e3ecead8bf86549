"""Lane following: beats constant velocity on a curved road, branches at a fork, falls back to CV,
survives cyclic lane graphs, and is served by ``evaluate``."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bevtraj.baselines import ConstantVelocity, LaneFollowing
from bevtraj.commands.evaluate import PREDICTORS
from bevtraj.conventions import FUTURE_STEPS
from bevtraj.data.collate import collate_samples
from bevtraj.data.map_crop import VectorMapConfig
from bevtraj.data.schema import Batch, DataError, Scene, Window
from bevtraj.data.vector_map import MapType, SceneMap
from bevtraj.data.windows import make_sample

T = 100
NOW = 30
LANE = int(MapType.LANE)
RADIUS, SPEED = 40.0, 10.0


def arc(radius: float, a0: float, a1: float, step: float = 0.5) -> np.ndarray:
    """Left-turning circle about (0, radius) from angle a0 to a1 (0 = the origin, heading +x)."""
    n = max(int(abs(a1 - a0) * radius / step), 2)
    a = np.linspace(a0, a1, n)
    return np.stack((radius * np.sin(a), radius - radius * np.cos(a)), 1)


def scene_on(
    path_xy: np.ndarray, heading: np.ndarray, vector_map: SceneMap | None, ego_xy: float = -5.0
) -> Scene:
    """A car driving ``path_xy`` (T, 2) and an ego parked at (ego_xy, 0)."""
    pos = np.stack((path_xy, np.tile([ego_xy, 0.0], (T, 1))))
    return Scene(
        name="s",
        source="memory",
        timestamps=np.arange(T) * 0.1,
        agent_ids=("car", "ego"),
        agent_types=np.zeros(2, dtype=np.int64),
        sizes=np.ones((2, 3)),
        positions=pos,
        headings=np.stack((heading, np.zeros(T))),
        valid=np.ones((2, T), bool),
        ego_index=1,
        keyframe=np.ones(T, bool),
        vector_map=vector_map,
    )


def curved_scene() -> Scene:
    """A car on a 40 m radius left curve at 10 m/s, the curve's centreline as the only lane."""
    t = (np.arange(T) - NOW) * 0.1
    a = SPEED * t / RADIUS
    xy = np.stack((RADIUS * np.sin(a), RADIUS - RADIUS * np.cos(a)), 1)
    lane = arc(RADIUS, -1.5, 2.5)
    return scene_on(xy, a, SceneMap((lane,), np.array([LANE]), ((),)))


def batch_of(scene: Scene, cfg: VectorMapConfig | None = None) -> Batch:
    return collate_samples([make_sample(scene, Window("s", NOW, 0), vector_map=cfg or VectorMapConfig())])


def fde(pred: torch.Tensor, batch: Batch) -> float:
    """Best-of-K final displacement error of one target."""
    gt = batch.agents_future[0, 0, -1, :2]
    return float((pred[0, :, -1, :2] - gt).norm(dim=-1).min())


def test_beats_constant_velocity_on_a_curved_road() -> None:
    batch = batch_of(curved_scene())
    lf = LaneFollowing()
    pred = lf.predict(batch)
    assert pred.trajs.shape == (1, 6, FUTURE_STEPS, 5)
    assert torch.allclose(pred.probs.sum(-1), torch.ones(1))
    cv = ConstantVelocity().predict(batch)
    lf_fde, cv_fde = fde(pred.trajs, batch), fde(cv.trajs, batch)
    assert lf_fde < 0.5 and cv_fde > 10.0  # 60 m along a 40 m radius curve: CV drifts far off
    # An independent check: the lane-following mean is the GT itself, 10 m/s along the arc.
    gt = batch.agents_future[0, 0, :, :2]
    assert float((pred.trajs[0, 0, :, :2] - gt).norm(dim=-1).max()) < 0.5
    assert lf.stats == {"lane matched": 1}


def fork_scene(turning: bool) -> Scene:
    """A straight approach lane that forks into a straight and a 30 m radius left branch at x = 5,
    5 m ahead of the car (at 10 m/s, turning with yaw rate 0.15 rad/s or not): 1 s ahead the left
    branch has turned 0.17 rad."""
    approach = np.stack((np.linspace(-40, 5, 91), np.zeros(91)), 1)
    straight = np.stack((np.linspace(5, 120, 231), np.zeros(231)), 1)
    left = arc(30.0, 0.0, np.pi / 2) + np.array([5.0, 0.0])
    m = SceneMap((approach, straight, left), np.array([LANE] * 3), ((1, 2), (), ()))
    t = (np.arange(T) - NOW) * 0.1
    xy = np.stack((10 * t, np.zeros(T)), 1)
    heading = 0.15 * t if turning else np.zeros(T)  # a yaw rate that the left branch agrees with
    return scene_on(xy, heading, m)


def test_one_mode_per_route_with_probabilities_from_heading_agreement() -> None:
    for turning in (False, True):
        pred = LaneFollowing().predict(batch_of(fork_scene(turning)))
        probs = pred.probs[0]
        assert (probs[:2] > 0).all() and (probs[2:] == 0).all()  # two routes, padding repeats the best
        assert torch.equal(pred.trajs[0, 2], pred.trajs[0, 0])
        ends = pred.trajs[0, :2, -1, :2]
        left_first = bool(ends[0, 1] > 5.0)
        assert left_first == turning  # the branch the heading agrees with ranks first
        assert ends[:, 1].max() > 20.0 and ends[:, 1].min().abs() < 0.5
    one = LaneFollowing(k=1).predict(batch_of(fork_scene(False)))
    assert one.trajs.shape[1] == 1 and float(one.probs[0, 0]) == pytest.approx(1.0)


def test_falls_back_to_constant_velocity_without_a_lane() -> None:
    far_lane = SceneMap((np.array([[300.0, 0.0], [400.0, 0.0]]),), np.array([LANE]), ((),))
    across = SceneMap((np.array([[5.0, -30.0], [5.0, 30.0]]),), np.array([LANE]), ((),))  # 90 degrees off
    painted = SceneMap((np.array([[-50.0, 0.0], [100.0, 0.0]]),), np.array([int(MapType.LINE_SOLID)]), ((),))
    base = curved_scene()
    lf = LaneFollowing()
    for m, reason in (
        (far_lane, "no lane in the crop"),
        (across, "no lane matched"),
        (painted, "no lane in the crop"),
    ):
        scene = scene_on(base.positions[0], base.headings[0], m)
        batch = batch_of(scene)
        pred = lf.predict(batch)
        cv = ConstantVelocity().predict(batch)
        assert torch.allclose(pred.trajs[:, 0], cv.trajs[:, 0])
        assert pred.probs[0].tolist() == [1.0, 0, 0, 0, 0, 0]
        assert lf.stats[f"constant velocity: {reason}"] >= 1


def test_cyclic_lane_graph_terminates() -> None:
    # Two 3 m lanes that succeed each other (a tiny loop) and a ring: each route is cut at the cycle.
    a = np.array([[-1.0, 0.0], [2.0, 0.0]])
    b = np.array([[2.0, 0.0], [-1.0, 0.01]])
    ring = arc(10.0, 0.0, 2 * np.pi - 0.01)
    m = SceneMap((a, b, ring), np.array([LANE] * 3), ((1,), (0,), ()))
    base = curved_scene()
    pred = LaneFollowing().predict(batch_of(scene_on(base.positions[0], base.headings[0], m)))
    assert torch.isfinite(pred.trajs).all() and torch.allclose(pred.probs.sum(-1), torch.ones(1))


def test_needs_a_map_in_the_batch_and_is_registered() -> None:
    batch = collate_samples([make_sample(curved_scene(), Window("s", NOW, 0))])
    with pytest.raises(DataError, match="vector map"):
        LaneFollowing().predict(batch)
    built = PREDICTORS["lane_following"](None)  # type: ignore[arg-type]
    assert isinstance(built, LaneFollowing) and built.vector_map.range_m == 50.0 and not built.uses_sensors
    with pytest.raises(ValueError):
        LaneFollowing(k=0)


def test_evaluate_builds_the_windows_with_the_map() -> None:
    from tests.eval.test_evaluate import MemorySource

    from bevtraj.eval.evaluate import evaluate

    scene = curved_scene()
    results = evaluate(
        LaneFollowing(), MemorySource([scene], keyframes_only=False), "all", ("paper",), progress=False
    )
    cv = evaluate(
        ConstantVelocity(), MemorySource([scene], keyframes_only=False), "all", ("paper",), progress=False
    )
    assert results["num_scored"] > 0
    assert results["protocols"]["paper"]["minFDE1"] < 0.25 * cv["protocols"]["paper"]["minFDE1"]
