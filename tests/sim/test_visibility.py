"""Visibility-based annotation: LiDAR occlusion, hysteresis, 2 Hz keyframe labels, and the scenes
and windows built from partially annotated tracks."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from bevtraj.conventions import FUTURE_STEPS, AgentType
from bevtraj.data import targets
from bevtraj.data.sources.sim import select_windows, world_scene
from bevtraj.sim import visibility as vis
from bevtraj.sim.config import SensorConfig, WorldConfig
from bevtraj.sim.lidar import render_sweep
from bevtraj.sim.parameters import VIS_GAP_STEPS, VIS_MIN_RETURNS, VIS_MIN_VEHICLE_TRACK_RETURNS
from bevtraj.sim.raster import Material
from bevtraj.sim.scenery import Boxes
from bevtraj.sim.traffic import Tracks
from bevtraj.sim.world import _rng, build_world

CLEAN_RIG = SensorConfig(
    lidar_azimuth_res_deg=0.25,
    lidar_sweeps=1,
    lidar_dropout=0.0,
    lidar_range_noise_m=0.0,
    lidar_max_range_m=70.0,
)
"""A noise-free 32-beam LiDAR whose columns match the visibility buffer's 0.25 degree bins."""


def _boxes(rows: list[tuple[float, float, float, float, float]]) -> Boxes:
    """Axis-aligned boxes from (x, y, half length, half width, height) rows, instances 0, 1, ..."""
    a = np.asarray(rows, dtype=np.float64)
    n = len(a)
    return Boxes(
        a[:, :2],
        np.zeros(n),
        a[:, 2:4],
        np.column_stack((np.zeros(n), a[:, 4])),
        np.full(n, Material.VEHICLE, np.uint8),
        np.arange(n, dtype=np.int64),
        np.zeros((n, 3), np.float32),
    )


def test_occlusion_by_hand() -> None:
    # LiDAR at the origin, 1.84 m high. A 10 m wall at x = 10 hides a car at x = 20 behind it; a
    # 0.5 m hedge at y = 20 does not hide the 1.5 m car 10 m behind it (beams pass over the hedge);
    # a 3.5 m truck behind a 1.6 m car that covers its whole azimuth is seen above the car; a car
    # 90 m away is out of the 70 m range.
    boxes = _boxes(
        [
            (10.0, 0.0, 0.5, 6.0, 10.0),  # 0 wall
            (20.0, 0.0, 2.3, 0.9, 1.5),  # 1 car behind the wall
            (0.0, 20.0, 0.9, 3.0, 0.5),  # 2 hedge (crosses the line of sight y axis)
            (0.0, 30.0, 0.9, 2.3, 1.5),  # 3 car behind the hedge
            (-8.0, 0.0, 2.3, 1.2, 1.6),  # 4 car
            (-16.0, 0.0, 5.0, 1.2, 3.5),  # 5 truck behind car 4, taller than the sensor
            (0.0, -90.0, 2.3, 0.9, 1.5),  # 6 car out of range
        ]
    )
    seen = vis.box_returns(np.zeros(2), boxes, np.ones(len(boxes), dtype=bool), CLEAN_RIG) >= VIS_MIN_RETURNS
    assert seen.tolist() == [True, False, True, True, True, True, False]


def test_visibility_agrees_with_ray_cast_lidar() -> None:
    # The independent check: the LiDAR renderer's own instance hits at the buffer's resolution.
    cfg = WorldConfig.preset("tiny").with_updates(p_rain=0.0, sensors=CLEAN_RIG)
    table = np.zeros((2, 2), dtype=int)  # [visible, has >= VIS_MIN_RETURNS hits]
    for seed in (0, 1):
        w = build_world(seed, cfg)
        seen = vis.lidar_returns(w.tracks, w.scenery.boxes, cfg.sensors) >= VIS_MIN_RETURNS
        for t in range(20, cfg.num_steps, 15):
            sweep = render_sweep(w.boxes_at(t), w.raster, w.ego_pose(t), cfg.sensors, _rng(0, 3, t), False)
            hits = np.bincount(sweep.instance[sweep.instance >= 0], minlength=len(w.tracks.types))
            rows = np.flatnonzero(w.tracks.valid[:, t])
            rows = rows[rows != w.tracks.ego]
            clear = (hits[rows] == 0) | (hits[rows] >= 2 * VIS_MIN_RETURNS)  # far from the threshold
            for a in rows[clear]:
                table[int(seen[a, t]), int(hits[a] > 0)] += 1
    assert table[1, 1] >= 30 and table[0, 0] >= 30  # both outcomes occur
    agree = (table[0, 0] + table[1, 1]) / table.sum()
    assert agree >= 0.95, table


def test_labelled_tracks_by_hand() -> None:
    # A vehicle is labelled at all only if some step reached VIS_MIN_VEHICLE_TRACK_RETURNS returns;
    # other types keep the per-step rule alone.
    n = VIS_MIN_VEHICLE_TRACK_RETURNS
    returns = np.array([[0, n - 1, 3], [0, n, 0], [2, 2, 2], [2, 0, 0]], dtype=np.float64)
    types = np.array([AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN, AgentType.OTHER])
    np.testing.assert_array_equal(vis.labelled_tracks(returns, types), [False, True, True, True])


def test_far_thinly_hit_parked_car_is_not_labelled() -> None:
    # Ego at the origin, a parked car 10 m ahead broadside, one 62 m away end-on (one beam, a few
    # bins: visible at every step, never enough returns for its shape) and a pedestrian 40 m away
    # (as few returns, but labelled: small agents keep the per-step rule).
    rows = [(0.0, 0.0), (0.0, 10.0), (62.0, 0.0), (0.0, -40.0)]
    cfg = WorldConfig.preset("tiny").with_updates(sensors=CLEAN_RIG)
    t = cfg.num_steps
    tracks = Tracks(
        types=np.array([AgentType.VEHICLE, AgentType.VEHICLE, AgentType.VEHICLE, AgentType.PEDESTRIAN]),
        sizes=np.array([[4.6, 1.9, 1.6], [4.6, 1.9, 1.5], [4.6, 1.9, 1.5], [0.6, 0.6, 1.75]]),
        positions=np.repeat(np.asarray(rows, dtype=np.float64)[:, None], t, axis=1),
        headings=np.zeros((4, t)),
        valid=np.ones((4, t), dtype=bool),
        ego=0,
        parked=np.array([False, True, True, False]),
        heavy=False,
    )
    no_scenery = Boxes.empty()
    returns = vis.lidar_returns(tracks, no_scenery, CLEAN_RIG)
    assert returns[1].min() >= VIS_MIN_VEHICLE_TRACK_RETURNS
    assert VIS_MIN_RETURNS <= returns[2].min() and returns[2].max() < VIS_MIN_VEHICLE_TRACK_RETURNS
    assert VIS_MIN_RETURNS <= returns[3].min() and returns[3].max() < VIS_MIN_VEHICLE_TRACK_RETURNS
    valid = vis.annotate(tracks, no_scenery, cfg, np.random.default_rng(0)).valid
    np.testing.assert_array_equal(valid.all(axis=1), [True, True, False, True])
    assert not valid[2].any()


def test_fill_gaps_by_hand() -> None:
    visible = np.array([[0, 1, 0, 0, 1, 0, 0, 0, 1, 0], [1, 0, 1, 0, 0, 0, 0, 0, 0, 1]], dtype=bool)
    exists = np.ones_like(visible)
    exists[1, 1] = False  # a step where the agent does not exist is never annotated
    out = vis.fill_gaps(visible, exists, max_gap=2)
    want = np.array([[0, 1, 1, 1, 1, 0, 0, 0, 1, 0], [1, 0, 1, 0, 0, 0, 0, 0, 0, 1]], dtype=bool)
    np.testing.assert_array_equal(out, want)


def test_keyframe_labels_by_hand() -> None:
    t_steps = 26
    keyframe = np.arange(t_steps) % 5 == 0  # 0, 5, 10, 15, 20, 25
    pos = np.zeros((2, t_steps, 2))
    head = np.zeros((2, t_steps))
    pos[1, 0], pos[1, 5], pos[1, 10], pos[1, 20] = (0.0, 0.0), (10.0, 5.0), (12.0, 5.0), (40.0, 0.0)
    head[1, 0], head[1, 5], head[1, 10] = 3.0, -3.0, -3.0
    pos[1, 3] = (99.0, 99.0)  # a true in-between value the 2 Hz labels must not keep
    annotated = np.zeros((2, t_steps), dtype=bool)
    annotated[1, [0, 1, 5, 10, 20]] = True  # keyframes 0, 5, 10 and 20 (15 missing)
    valid, p, h = vis.keyframe_labels(pos, head, annotated, keyframe, ego=0)
    want = np.zeros(t_steps, dtype=bool)
    want[0:11] = True
    want[20] = True
    np.testing.assert_array_equal(valid[1], want)
    assert valid[0].all()  # the ego
    np.testing.assert_allclose(p[1, 3], (6.0, 3.0))  # 0.6 of the way from step 0 to step 5
    np.testing.assert_allclose(p[1, 7], (10.8, 5.0))
    np.testing.assert_allclose(p[1, 20], (40.0, 0.0))
    # 3.0 -> -3.0 rad turns the short way through pi: 3.0 + 0.4 * (2 pi - 6) at step 2.
    np.testing.assert_allclose(h[1, 2], 3.0 + 0.4 * (2 * np.pi - 6.0))


@pytest.fixture(scope="module")
def tiny_world():
    return build_world(2, WorldConfig.preset("tiny"))


def test_labels_follow_visibility_and_sensors_see_everything(tiny_world) -> None:
    w = tiny_world
    lab, tr = w.labels, w.tracks
    assert not (lab.valid & ~tr.valid).any()
    assert lab.valid[tr.ego].all()
    assert (tr.valid & ~lab.valid).sum() > 0.1 * tr.valid.sum()  # visibility really drops steps
    returns = vis.lidar_returns(tr, w.scenery.boxes, w.config.sensors)
    labelled = vis.labelled_tracks(returns, tr.types)
    labelled[tr.ego] = True
    seen = (returns >= VIS_MIN_RETURNS) & labelled[:, None]
    np.testing.assert_array_equal(lab.valid[seen], True)
    assert not lab.valid[~labelled].any()
    t = w.config.sensor_steps()[0]
    hidden = np.flatnonzero(tr.valid[:, t] & ~lab.valid[:, t])
    assert len(hidden) and set(hidden) <= set(w.boxes_at(t).instance.tolist())  # still rendered
    scene = world_scene(w, "s", sensors=False)
    np.testing.assert_array_equal(scene.valid, lab.valid)
    np.testing.assert_array_equal(scene.positions[~scene.valid], 0.0)


def test_visibility_off_annotates_every_existing_step() -> None:
    w = build_world(2, WorldConfig.preset("tiny").with_updates(visibility_labels=False))
    np.testing.assert_array_equal(w.labels.valid, w.tracks.valid)
    assert w.labels.keyframe.all()


def test_keyframe_mode_world() -> None:
    cfg = WorldConfig.preset("tiny").with_updates(keyframe_labels=True)
    w = build_world(2, cfg)
    plain = build_world(2, WorldConfig.preset("tiny"))
    key = np.flatnonzero(w.labels.keyframe)
    assert key[0] == cfg.sensor_start % 5 and (np.diff(key) == 5).all()
    assert set(cfg.sensor_steps()) <= set(key.tolist())
    # At keyframes: the 10 Hz annotations and the true poses plus the same annotation error.
    np.testing.assert_array_equal(w.labels.valid[:, key], plain.labels.valid[:, key])
    np.testing.assert_array_equal(w.labels.jitter, plain.labels.jitter)
    both = w.labels.valid[:, key]
    true = w.tracks.positions[:, key] + w.labels.jitter[:, key]
    np.testing.assert_allclose(w.labels.positions[:, key][both], true[both])
    # Between keyframes: valid exactly where both neighbouring keyframes are annotated.
    for i in range(len(key) - 1):
        inner = slice(key[i] + 1, key[i + 1])
        want = (both[:, i] & both[:, i + 1])[:, None] & w.tracks.valid[:, inner]
        want[w.tracks.ego] = True
        np.testing.assert_array_equal(w.labels.valid[:, inner], want)
    assert (w.labels.valid != plain.labels.valid).any()


def test_config_checks_and_presets() -> None:
    with pytest.raises(ValueError, match="keyframe_labels needs sensor_stride"):
        WorldConfig(keyframe_labels=True, sensor_stride=7)
    with pytest.raises(ValueError, match="visibility_labels must be a bool"):
        WorldConfig(visibility_labels=1)  # type: ignore[arg-type]
    demo = WorldConfig.preset("demo")
    assert demo.visibility_labels and not demo.keyframe_labels
    assert (demo.sensors.lidar_azimuth_res_deg, demo.sensors.image_width) == (1.0, 112)
    real = WorldConfig.preset("realistic").sensors
    assert (real.lidar_beams, real.lidar_max_range_m, real.image_width, real.image_height) == (
        32,
        100.0,
        1600,
        900,
    )
    assert 0.1 <= real.lidar_azimuth_res_deg <= 0.4


def test_windows_need_a_valid_now_and_a_full_future(tiny_world) -> None:
    cfg = tiny_world.config
    scene = world_scene(tiny_world, "s", sensors=False)
    wins = select_windows(scene, cfg)
    assert wins
    rule = {
        (w.time_index, w.target_index)
        for w in targets.select_windows(
            scene, types=(AgentType.VEHICLE, AgentType.CYCLIST), require_full_future=True, min_past_valid=1
        )
    }
    for w in wins:
        t, a = w.time_index, w.target_index
        assert scene.valid[a, t] and scene.valid[a, t + 1 : t + 1 + FUTURE_STEPS].all()
        if a != scene.ego_index:
            assert (t, a) in rule  # the real-data sources' rule (min_past_valid=1)


def test_gap_constant_is_used(tiny_world) -> None:
    # Annotated runs inside a track are separated by more than VIS_GAP_STEPS missing steps.
    lab, tr = tiny_world.labels, tiny_world.tracks
    for a in range(len(tr.types)):
        steps = np.flatnonzero(lab.valid[a])
        gaps = np.diff(steps) - 1
        inner = gaps[gaps > 0]
        exists_between = [
            tr.valid[a, s + 1 : s + 1 + g].all() for s, g in zip(steps[:-1], gaps, strict=True) if g > 0
        ]
        assert all(g > VIS_GAP_STEPS for g, e in zip(inner, exists_between, strict=True) if e)


def _straight_tracks(speeds: list[float], sizes: list[tuple[float, float, float]], t_steps: int) -> Tracks:
    """Agents driving straight at constant ``speeds`` with headings 0, pi/2, ... (row 0 is the ego)."""
    n = len(speeds)
    heads = (np.arange(n) % 4) * np.pi / 2
    time = np.arange(t_steps) * 0.1
    dirs = np.stack((np.cos(heads), np.sin(heads)), axis=-1)
    pos = (
        np.asarray(speeds)[:, None, None] * time[None, :, None] * dirs[:, None]
        + 10.0 * np.arange(n)[:, None, None]
    )
    return Tracks(
        types=np.zeros(n, dtype=np.int64),
        sizes=np.asarray(sizes, dtype=np.float64),
        positions=pos,
        headings=np.repeat(heads[:, None], t_steps, axis=1),
        valid=np.ones((n, t_steps), dtype=bool),
        ego=0,
        parked=np.zeros(n, dtype=bool),
        heavy=False,
    )


def test_label_jitter_deterministic_zero_off_and_linear_between_keyframes() -> None:
    t_steps = 23
    keyframe = (np.arange(t_steps) - 2) % 5 == 0  # keyframes 2, 7, 12, 17, 22
    tracks = _straight_tracks([8.0, 8.0, 0.0, 1.0], [(4.5, 1.9, 1.5)] * 4, t_steps)
    j = vis.label_jitter(tracks, keyframe, 0.1, np.random.default_rng(5))
    np.testing.assert_array_equal(j, vis.label_jitter(tracks, keyframe, 0.1, np.random.default_rng(5)))
    assert not np.array_equal(j, vis.label_jitter(tracks, keyframe, 0.1, np.random.default_rng(6)))
    np.testing.assert_array_equal(vis.label_jitter(tracks, keyframe, 0.0, np.random.default_rng(5)), 0.0)
    np.testing.assert_array_equal(j[0], 0.0)  # the ego
    np.testing.assert_array_equal(j[2], 0.0)  # a standing agent keeps its box
    assert np.abs(j[1]).max() > 0 and np.abs(j[3]).max() > 0
    # Below LABEL_JITTER_FULL_SPEED the error shrinks with the speed: the same draws, scaled.
    fast = _straight_tracks([8.0, 8.0, 0.0, 8.0], [(4.5, 1.9, 1.5)] * 4, t_steps)
    j_fast = vis.label_jitter(fast, keyframe, 0.1, np.random.default_rng(5))
    np.testing.assert_allclose(j[3], j_fast[3] * 1.0 / vis.LABEL_JITTER_FULL_SPEED, atol=1e-12)
    # Exactly linear between keyframes.
    for k0, k1 in itertools.pairwise([2, 7, 12, 17, 22]):
        for t in range(k0, k1 + 1):
            w = (t - k0) / (k1 - k0)
            np.testing.assert_allclose(j[:, t], (1 - w) * j[:, k0] + w * j[:, k1], atol=1e-12)
    # The extrapolated ends stay on the line through the end segments.
    np.testing.assert_allclose(j[:, 0] - j[:, 1], j[:, 1] - j[:, 2], atol=1e-12)
    np.testing.assert_allclose(j[:, 22] - j[:, 21], j[:, 21] - j[:, 20], atol=1e-12)


def test_label_jitter_magnitude_as_configured() -> None:
    # Many vehicles at full speed: along-heading std = sigma * sqrt((1 - q) + q * k^2), across it
    # LABEL_JITTER_LATERAL times that; a box twice as long has sqrt(2) times the error.
    from bevtraj.sim.parameters import (
        LABEL_JITTER_LATERAL,
        LABEL_JITTER_OUTLIER_SCALE,
        LABEL_JITTER_OUTLIER_SHARE,
    )

    n, t_steps, sigma = 801, 201, 0.05
    sizes = [(4.5, 1.9, 1.5)] * n
    sizes[1::2] = [(9.0, 1.9, 3.0)] * (n // 2)
    tracks = _straight_tracks([10.0] * n, sizes, t_steps)
    keyframe = np.arange(t_steps) % 5 == 0
    j = vis.label_jitter(tracks, keyframe, sigma, np.random.default_rng(0))[1:, keyframe]
    heads = tracks.headings[1:, :1]
    lon = np.cos(heads) * j[..., 0] + np.sin(heads) * j[..., 1]
    lat = -np.sin(heads) * j[..., 0] + np.cos(heads) * j[..., 1]
    q, k = LABEL_JITTER_OUTLIER_SHARE, LABEL_JITTER_OUTLIER_SCALE
    want = sigma * np.sqrt((1 - q) + q * k**2)
    short, long = slice(1, None, 2), slice(0, None, 2)  # rows 1, 3, ... of the agents are 4.5 m
    assert lon[short].std() == pytest.approx(want, rel=0.05)
    assert lon[long].std() == pytest.approx(want * np.sqrt(2), rel=0.05)
    assert lat[short].std() == pytest.approx(want * LABEL_JITTER_LATERAL, rel=0.05)
    # The core: the median |error| of the mixture is close to a Gaussian's 0.674 sigma.
    assert np.median(np.abs(lon[short])) == pytest.approx(0.674 * sigma, rel=0.15)
    assert abs(lon[short].mean()) < 0.05 * want


def test_world_label_jitter_seeded_and_switch(tiny_world) -> None:
    w = tiny_world
    cfg = w.config
    assert cfg.label_jitter_m > 0
    again = build_world(2, cfg)
    np.testing.assert_array_equal(again.labels.jitter, w.labels.jitter)
    np.testing.assert_array_equal(again.labels.positions, w.labels.positions)
    lab, tr = w.labels, w.tracks
    np.testing.assert_array_equal(lab.positions[lab.valid], (tr.positions + lab.jitter)[lab.valid])
    np.testing.assert_array_equal(lab.headings, tr.headings)  # headings untouched
    assert np.abs(lab.jitter[lab.valid]).max() > 0
    np.testing.assert_array_equal(lab.jitter[tr.ego], 0.0)
    np.testing.assert_array_equal(lab.jitter[tr.parked], 0.0)  # parked cars keep their box
    other = build_world(3, cfg)
    assert np.abs(other.labels.jitter).sum() != pytest.approx(np.abs(lab.jitter).sum())
    off = build_world(2, cfg.with_updates(label_jitter_m=0.0))
    np.testing.assert_array_equal(off.labels.jitter, 0.0)
    np.testing.assert_array_equal(off.labels.positions, tr.positions)
    np.testing.assert_array_equal(off.labels.valid, lab.valid)  # the jitter moves labels only


@pytest.mark.parametrize("bad", [-0.01, 1.5, float("nan"), True, "0.1"])
def test_label_jitter_config_checked(bad: object) -> None:
    with pytest.raises(ValueError, match="label_jitter_m"):
        WorldConfig(label_jitter_m=bad)  # type: ignore[arg-type]
