"""Scene statistics on hand-built scenes with hand-computed values."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
import pytest

from bevtraj.conventions import AgentType
from bevtraj.data import statistics as st
from bevtraj.data.schema import Scene

V, P, O = AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.OTHER


def make_scene(
    xs: list[list[float]],
    times: list[float],
    types: list[AgentType] | None = None,
    headings: list[list[float]] | None = None,
    valid: list[list[bool]] | None = None,
    ys: list[list[float]] | None = None,
    keyframe: list[bool] | None = None,
) -> Scene:
    """Agents moving along x (row 0 is the ego) at the given time stamps."""
    a, t = len(xs), len(times)
    pos = np.zeros((a, t, 2))
    pos[..., 0] = xs
    if ys is not None:
        pos[..., 1] = ys
    return Scene(
        name="hand",
        source="test",
        timestamps=np.asarray(times, dtype=np.float64),
        agent_ids=tuple(f"a{i}" for i in range(a)),
        agent_types=np.asarray([int(k) for k in (types or [V] * a)], dtype=np.int64),
        sizes=np.ones((a, 3)),
        positions=pos,
        headings=np.zeros((a, t)) if headings is None else np.asarray(headings, dtype=np.float64),
        valid=np.ones((a, t), dtype=bool) if valid is None else np.asarray(valid, dtype=bool),
        ego_index=0,
        keyframe=np.ones(t, dtype=bool) if keyframe is None else np.asarray(keyframe, dtype=bool),
    )


def test_track_grid_keeps_measured_steps_then_thins() -> None:
    times = [0.1 * i for i in range(11)]
    xs = [[float(i) for i in range(11)]]
    real = make_scene(xs, times, keyframe=[i % 5 == 0 for i in range(11)])
    assert st.track_grid(real).steps.tolist() == [0, 5, 10]
    sim = make_scene(xs, times)
    grid = st.track_grid(sim, stride=5)
    assert grid.steps.tolist() == [0, 5, 10]
    np.testing.assert_allclose(grid.times, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(grid.positions[0, :, 0], [0.0, 5.0, 10.0])
    with pytest.raises(ValueError, match="stride"):
        st.track_grid(sim, stride=0)


def test_derivatives_on_irregular_time_stamps() -> None:
    # Speeds 2 m/s over [0, 1] (middle 0.5 s) and 4 m/s over [1, 3] (middle 2 s): a = 2 / 1.5.
    grid = st.track_grid(make_scene([[0.0, 0.0, 0.0], [0.0, 2.0, 10.0]], [0.0, 1.0, 3.0]))
    k = st.kinematics(grid)
    np.testing.assert_allclose(k.speed[1], [0.0, 2.0, 4.0])
    assert k.speed_ok[1].tolist() == [False, True, True]
    assert k.accel[1, 2] == pytest.approx(2.0 / 1.5)
    assert k.accel_ok[1].tolist() == [False, False, True]
    assert not k.accel_ok[0].any()  # the standing ego has no acceleration samples


def test_acceleration_and_jerk_at_one_hz() -> None:
    # x = 0, 1, 3, 6, 8: speeds 1, 2, 3, 2; accelerations 1, 1, -1; jerks 0, -2.
    grid = st.track_grid(make_scene([[0.0] * 5, [0.0, 1.0, 3.0, 6.0, 8.0]], [0.0, 1.0, 2.0, 3.0, 4.0]))
    k = st.kinematics(grid)
    np.testing.assert_allclose(k.accel[1, 2:], [1.0, 1.0, -1.0])
    np.testing.assert_allclose(k.jerk[1, 3:], [0.0, -2.0])
    assert k.jerk_ok[1].tolist() == [False, False, False, True, True]


def test_yaw_rate_and_curvature_use_heading_change_per_metre() -> None:
    # 5 m per 0.5 s (10 m/s), heading +0.1 rad per column: 0.2 rad/s and 0.02 1/m (radius 50 m).
    times = [0.0, 0.5, 1.0]
    grid = st.track_grid(
        make_scene([[0.0] * 3, [0.0, 5.0, 10.0]], times, headings=[[0.0] * 3, [0.0, 0.1, 0.2]])
    )
    k = st.kinematics(grid)
    np.testing.assert_allclose(k.yaw_rate[1, 1:], [0.2, 0.2])
    np.testing.assert_allclose(k.curvature[1, 1:], [0.02, 0.02])
    assert not k.turn_ok[0].any()  # slower than CURVE_SPEED


def test_heading_change_wraps_across_pi() -> None:
    grid = st.track_grid(
        make_scene(
            [[0.0] * 2, [0.0, 5.0]], [0.0, 1.0], headings=[[0.0] * 2, [math.pi - 0.05, -math.pi + 0.05]]
        )
    )
    assert st.kinematics(grid).yaw_rate[1, 1] == pytest.approx(0.1)


def test_path_lengths_skip_invalid_columns() -> None:
    xs = [[0.0, 0.0, 0.0, 0.0], [0.0, 3.0, 100.0, 7.0]]
    valid = [[True] * 4, [True, True, False, True]]
    grid = st.track_grid(make_scene(xs, [0.0, 1.0, 2.0, 3.0], valid=valid))
    np.testing.assert_allclose(st.path_lengths(grid), [0.0, 3.0])


def test_near_ego_counts_per_frame() -> None:
    # Ego at x = 0 then x = 10; agents at 30 m, 60 m and an invalid one.
    xs = [[0.0, 10.0], [30.0, 30.0], [60.0, 60.0], [5.0, 5.0]]
    valid = [[True, True], [True, True], [True, True], [False, True]]
    grid = st.track_grid(make_scene(xs, [0.0, 1.0], types=[V, V, P, V], valid=valid))
    near = st.near_ego(grid)
    assert near.tolist() == [[False, False], [True, True], [False, True], [False, True]]
    np.testing.assert_allclose(st.ego_distances(grid)[1], [30.0, 20.0])
    assert st.counts_per_frame(grid, near).tolist() == [1, 3]
    peds = near & st.type_rows(grid, P)[:, None]
    assert st.counts_per_frame(grid, peds).tolist() == [0, 1]
    assert st.type_rows(grid, V).tolist() == [False, True, False, True]
    assert st.type_rows(grid, V, include_ego=True)[0]


def test_annotated_leaves_out_agents_valid_nowhere() -> None:
    xs = [[0.0, 1.0], [5.0, 5.0], [9.0, 9.0]]
    grid = st.track_grid(make_scene(xs, [0.0, 1.0], valid=[[True, True], [False, False], [False, True]]))
    assert st.annotated(grid).tolist() == [True, False, True]
    # Thinned to 2 columns of 4, an agent valid only between them is no track either.
    valid = [[True] * 4, [False, True, False, False]]
    grid = st.track_grid(make_scene([[0.0] * 4, [1.0] * 4], [0.0, 1.0, 2.0, 3.0], valid=valid), stride=2)
    assert st.annotated(grid).tolist() == [True, False]


def test_counts_skip_frames_without_the_ego() -> None:
    grid = st.track_grid(
        make_scene([[0.0, 0.0], [1.0, 1.0]], [0.0, 1.0], valid=[[True, False], [True, True]])
    )
    assert st.counts_per_frame(grid, np.ones((2, 2), dtype=bool)).tolist() == [2]


def test_horizon_completeness() -> None:
    # 1 Hz, 11 columns: frames 2..4 have 2 s before and 6 s after them.
    times = [float(i) for i in range(11)]
    valid = [[True] * 11, [i >= 1 for i in range(11)], [i <= 7 for i in range(11)]]
    grid = st.track_grid(make_scene([[0.0] * 11, [1.0] * 11, [2.0] * 11], times, valid=valid))
    past, future = st.horizon_completeness(grid, st.near_ego(grid))
    # Frame 2: agent 1 lacks column 0, agent 2 lacks columns 8..; frames 3, 4: agent 2 still lacks them.
    assert past.tolist() == [False, True, True, True, True, True]
    assert future.tolist() == [True, False, True, False, True, False]
    assert st.track_completeness(grid, np.array([1, 2])).tolist() == pytest.approx([10 / 11, 8 / 11])


def test_futures_classify_and_score_constant_velocity() -> None:
    # 1 Hz, 8 columns: "now" can only be column 1 (a velocity needs column 0, a 6 s future column 7).
    times = [float(i) for i in range(8)]
    cruise = [float(i) for i in range(8)]  # 1 m/s
    start = [0.0, 0.0, 1.0, 3.0, 6.0, 10.0, 15.0, 21.0]  # standing at "now", then 6 m/s
    xs = [[0.0] * 8, cruise, [5.0] * 8, start, cruise, cruise]
    turn = [0.0, 0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.5]  # +0.5 rad = 28.6 deg
    headings = [[0.0] * 8, [0.0] * 8, [0.0] * 8, [0.0] * 8, turn, [-h for h in turn]]
    grid = st.track_grid(make_scene(xs, times, headings=headings))
    f = st.futures(grid, st.near_ego(grid))
    assert f.count == 5
    np.testing.assert_allclose(f.speed_now, [1.0, 0.0, 0.0, 1.0, 1.0])
    np.testing.assert_allclose(f.max_speed, [1.0, 0.0, 6.0, 1.0, 1.0])
    np.testing.assert_allclose(f.heading_change, [0.0, 0.0, 0.0, 0.5, -0.5])
    np.testing.assert_allclose(f.cv_error[0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(f.cv_error[2], [1.0, 6.0, 21.0])
    assert st.standing_throughout(f).tolist() == [False, True, False, False, False]
    assert st.starting_from_stop(f).tolist() == [False, False, True, False, False]
    names = [st.MANOEUVRES[i] for i in st.manoeuvres(f)]
    assert names == ["straight", "stop", "straight", "left", "right"]


def test_futures_need_a_full_future() -> None:
    times = [float(i) for i in range(8)]
    valid = [[True] * 8, [i != 5 for i in range(8)]]
    grid = st.track_grid(make_scene([[0.0] * 8, [float(i) for i in range(8)]], times, valid=valid))
    assert st.futures(grid, st.near_ego(grid)).count == 0
    assert st.futures(grid, st.near_ego(grid)).cv_error.shape == (0, 3)


def test_lidar_sweep_stats_newest_sweep_by_range_from_the_sensor() -> None:
    pts = np.array(
        [
            [1.2, 0.0, 1.8, 0.0, 0.0],  # 0.3 m from the sensor at x = 0.9: dropped
            [10.9, 0.0, 0.2, 0.0, 0.0],  # 10 m, low
            [0.9, 30.0, 1.0, 0.0, 0.0],  # 30 m, high
            [50.9, 0.0, 3.0, 0.0, 0.0],  # 50 m, far, high
            [80.0, 0.0, 3.0, 0.0, 0.1],  # an older sweep: dropped
        ],
        dtype=np.float32,
    )
    s = st.lidar_sweep_stats(pts, sensor_xy=(0.9, 0.0))
    assert (s.points, s.far_points) == (3, 1)
    assert s.max_range_m == pytest.approx(50.0)
    assert s.high_share == pytest.approx(2 / 3)
    empty = st.lidar_sweep_stats(np.zeros((0, 5), np.float32), (0.0, 0.0))
    assert empty.points == 0 and math.isnan(empty.high_share)


def test_mean_saturation() -> None:
    img = np.full((63, 112, 3), 128, dtype=np.uint8)
    img[:, :56] = (200, 0, 0)  # pure red: S = 1; grey: S = 0
    assert st.mean_saturation(img) == pytest.approx(50.0)
    orange = np.zeros((4, 4, 3), dtype=np.uint8)
    orange[..., 0], orange[..., 1] = 200, 100  # S = (max - min) / max = (200 - 0) / 200 = 1
    assert st.mean_saturation(orange, size=(2, 2)) == pytest.approx(100.0)
    assert st.mean_saturation(np.zeros((8, 8, 3), np.uint8), size=None) == 0.0


def test_percentile_of_nothing_is_nan() -> None:
    assert math.isnan(st.percentile(np.zeros(0), 50))
    assert st.percentile(np.array([1.0, 2.0, 3.0, 4.0, 5.0]), 50) == 3.0


def test_scene_bootstrap_matches_the_enumerated_bootstrap_distribution() -> None:
    # Three scenes: the 27 equally likely resamples give the exact bootstrap distribution of the
    # mean; its 5 % and 95 % quantiles lie far from any atom boundary, so the Monte Carlo interval
    # must hit them exactly.
    values = np.array([0.0, 1.0, 5.0])
    exact = [values[list(c)].mean() for c in itertools.product(range(3), repeat=3)]
    lo, hi = np.quantile(exact, [0.05, 0.95], method="inverted_cdf")
    got = st.scene_bootstrap(lambda pick: {"mean": float(values[list(pick)].mean())}, 3, 20_000)
    assert got["mean"] == pytest.approx((lo, hi))
    assert (lo, hi) == pytest.approx((1 / 3, 11 / 3))


def test_scene_bootstrap_resamples_scenes_not_windows() -> None:
    # Two scenes of 100 windows, all standing in one and none in the other: a resample of scenes
    # is both scenes of one kind a quarter of the time each, so the pooled share's 90 % interval is
    # the whole [0, 1]; resampling the 200 windows would give about 0.44 .. 0.56.
    stand = [np.zeros(100), np.ones(100)]

    def share(pick: Sequence[int]) -> dict[str, float]:
        return {"standing": float(np.concatenate([stand[i] for i in pick]).mean())}

    got = st.scene_bootstrap(share, 2, 400, seed=3)
    assert got["standing"] == (0.0, 1.0)
    assert st.scene_bootstrap(share, 2, 400, seed=3) == got  # seeded: the same intervals again


def test_scene_bootstrap_refuses_what_it_cannot_resample() -> None:
    one = {"x": 1.0}
    with pytest.raises(ValueError, match="num_scenes >= 2"):
        st.scene_bootstrap(lambda pick: one, 1, 100)
    with pytest.raises(ValueError, match="resamples >= 1"):
        st.scene_bootstrap(lambda pick: one, 3, 0)
    with pytest.raises(ValueError, match="0 < level < 1"):
        st.scene_bootstrap(lambda pick: one, 3, 100, level=1.0)
