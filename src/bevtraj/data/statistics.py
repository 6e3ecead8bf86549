"""Statistics of driving scenes: kinematics, traffic around the ego, track completeness, sensors.

They measure how a world (the embedded one) compares with recorded streets (nuScenes), so every
function takes a scene's *measurements*: :func:`track_grid` keeps the steps a scene really measured
(``Scene.keyframe``: every step of a 10 Hz scene, every 5th of a nuScenes scene upsampled from its
2 Hz annotations), optionally thinned to every ``stride``-th, and every derivative is a backward
difference on those columns' own time stamps (a speed is placed at the middle of its interval, an
acceleration at the middle of two speeds, and so on). Interpolated steps are never differentiated.
Compare two sources on the same grid (the embedded world thinned to 2 Hz beside nuScenes' keyframes):
derivatives of a 10 Hz track are larger than those of the same track seen at 2 Hz.

Shapes: A = agents of the scene, S = grid columns, W = prediction windows, H = horizons,
P = LiDAR points.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import bootstrap

from bevtraj.conventions import AgentType
from bevtraj.data.schema import Scene
from bevtraj.geometry import wrap_angle
from bevtraj.typing import NDArray

MOVING_SPEED = 0.5
"""m/s: slower is standing (covers the 2 Hz annotation jitter of parked cars, ~0.1 m/s)."""
CURVE_SPEED = 2.0
"""m/s: yaw rates and curvatures are measured above this speed only (headings are noisy below)."""
NEAR_EGO_M = 50.0
"""An agent is near the ego within this distance (metres, centre to centre)."""
NEVER_MOVING_PATH_M = 6.0
"""A track whose whole path is at most this long never moves (parked)."""
STRAIGHT_RADIUS_M = 500.0
"""A step is near-straight when its turn radius exceeds this (|curvature| < 1 / 500 1/m)."""
TURN_DEG = 15.0
"""A 6 s future turns left / right when its heading changes by more than this."""
_TIME_TOL = 0.06
"""Seconds: a grid column counts as "h seconds later" within this tolerance."""


@dataclass(frozen=True)
class TrackGrid:
    """The tracks of one scene on its measurement grid.

    Attributes:
        times: (S,) float64 seconds of each column.
        steps: (S,) int64 scene step of each column.
        positions: (A, S, 2) float64 world x, y.
        headings: (A, S) float64 world yaw (radians).
        valid: (A, S) bool.
        types: (A,) int64 ``AgentType`` values.
        ego_index: Row of the ego.
    """

    times: NDArray
    steps: NDArray
    positions: NDArray
    headings: NDArray
    valid: NDArray
    types: NDArray
    ego_index: int

    @property
    def num_agents(self) -> int:
        return int(self.valid.shape[0])

    @property
    def num_columns(self) -> int:
        return int(self.valid.shape[1])


def track_grid(scene: Scene, stride: int = 1) -> TrackGrid:
    """The scene's measured steps (``Scene.keyframe``), every ``stride``-th of them.

    Args:
        scene: Any scene.
        stride: Keep every ``stride``-th measured step (5 thins a 10 Hz scene to 2 Hz).

    Returns:
        The grid (columns in time order).
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    steps = np.flatnonzero(np.asarray(scene.keyframe, dtype=bool))[::stride]
    return TrackGrid(
        times=np.asarray(scene.timestamps, dtype=np.float64)[steps],
        steps=steps.astype(np.int64),
        positions=np.asarray(scene.positions, dtype=np.float64)[:, steps],
        headings=np.asarray(scene.headings, dtype=np.float64)[:, steps],
        valid=np.asarray(scene.valid, dtype=bool)[:, steps],
        types=np.asarray(scene.agent_types, dtype=np.int64),
        ego_index=int(scene.ego_index),
    )


def _derivative(values: NDArray, ok: NDArray, times: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Backward difference along columns on irregular time stamps.

    Args:
        values: (A, S, ...) samples at ``times``.
        ok: (A, S) bool validity of ``values``.
        times: (S,) time of each column's sample.

    Returns:
        (A, S, ...) derivative (column s from columns s-1 and s; 0 where not ok), (A, S) ok (both
        samples ok; column 0 never), (S,) time of each derivative (the middle of its interval).
    """
    out = np.zeros_like(values, dtype=np.float64)
    good = np.zeros_like(ok, dtype=bool)
    mid = np.asarray(times, dtype=np.float64).copy()
    if values.shape[1] > 1:
        dt = np.diff(times).reshape((1, -1) + (1,) * (values.ndim - 2))
        out[:, 1:] = (values[:, 1:] - values[:, :-1]) / dt
        good[:, 1:] = ok[:, 1:] & ok[:, :-1]
        mid[1:] = (times[1:] + times[:-1]) / 2
    out[~good] = 0.0
    return out, good, mid


@dataclass(frozen=True)
class Kinematics:
    """Per-column kinematics of every agent of a grid (each derivative with its own validity).

    Column s of a first derivative covers columns s-1..s, of a second s-2..s, of a third s-3..s.

    Attributes:
        speed: (A, S) m/s, from the displacement since the previous column.
        speed_ok: (A, S) bool.
        accel: (A, S) longitudinal acceleration (change of speed), m/s².
        accel_ok: (A, S) bool: valid and moving (either speed > ``MOVING_SPEED``).
        jerk: (A, S) change of ``accel``, m/s³.
        jerk_ok: (A, S) bool: both accelerations ok.
        yaw_rate: (A, S) heading change since the previous column, rad/s.
        curvature: (A, S) heading change per metre travelled, 1/m (signed, left positive).
        turn_ok: (A, S) bool: ``yaw_rate`` and ``curvature`` valid (speed > ``CURVE_SPEED``).
    """

    speed: NDArray
    speed_ok: NDArray
    accel: NDArray
    accel_ok: NDArray
    jerk: NDArray
    jerk_ok: NDArray
    yaw_rate: NDArray
    curvature: NDArray
    turn_ok: NDArray


def kinematics(grid: TrackGrid) -> Kinematics:
    """Speeds, accelerations, jerks, yaw rates and curvatures by backward differences (see module)."""
    vel, v_ok, t_v = _derivative(grid.positions, grid.valid, grid.times)
    speed = np.linalg.norm(vel, axis=-1)
    acc, a_ok, t_a = _derivative(speed, v_ok, t_v)
    moving = speed > MOVING_SPEED
    prev_moving = np.zeros_like(moving)
    prev_moving[:, 1:] = moving[:, :-1]
    a_ok &= moving | prev_moving
    jerk, j_ok, _ = _derivative(acc, a_ok, t_a)
    dh = np.zeros_like(grid.headings)
    dh[:, 1:] = wrap_angle(grid.headings[:, 1:] - grid.headings[:, :-1])
    dt = np.ones(grid.num_columns)
    dt[1:] = np.diff(grid.times)
    turn_ok = v_ok & (speed > CURVE_SPEED)
    yaw_rate = np.where(turn_ok, dh / dt, 0.0)
    step_m = speed * dt
    curvature = np.where(turn_ok, dh / np.where(turn_ok, step_m, 1.0), 0.0)
    return Kinematics(speed, v_ok, acc, a_ok, jerk, j_ok, yaw_rate, curvature, turn_ok)


def path_lengths(grid: TrackGrid) -> NDArray:
    """(A,) metres travelled by each agent, summed over consecutive valid columns."""
    step = np.linalg.norm(np.diff(grid.positions, axis=1), axis=-1)
    both = grid.valid[:, 1:] & grid.valid[:, :-1]
    return np.where(both, step, 0.0).sum(axis=1)


def ego_distances(grid: TrackGrid) -> NDArray:
    """(A, S) distance of each agent to the ego (NaN where either is invalid, and on the ego's row)."""
    e = grid.ego_index
    d = np.linalg.norm(grid.positions - grid.positions[e][None], axis=-1)
    d = np.where(grid.valid & grid.valid[e][None], d, np.nan)
    d[e] = np.nan
    return d


def near_ego(grid: TrackGrid, radius_m: float = NEAR_EGO_M) -> NDArray:
    """(A, S) bool: the agent (never the ego) is valid and within ``radius_m`` of the ego."""
    d = ego_distances(grid)
    return np.nan_to_num(d, nan=np.inf) <= radius_m


def counts_per_frame(grid: TrackGrid, mask: NDArray) -> NDArray:
    """(F,) number of agents with ``mask`` in each column where the ego is valid.

    Args:
        grid: The grid.
        mask: (A, S) bool, e.g. ``near_ego(grid) & (types == VEHICLE)[:, None]``.
    """
    frames = grid.valid[grid.ego_index]
    return np.asarray(mask, dtype=bool)[:, frames].sum(axis=0).astype(np.int64)


def _columns_within(times: NDArray, i: int, start_s: float, end_s: float) -> NDArray:
    """Columns with ``start_s <= times - times[i] <= end_s`` (tolerant)."""
    rel = times - times[i]
    return np.flatnonzero((rel >= start_s - _TIME_TOL) & (rel <= end_s + _TIME_TOL))


def _column_at(times: NDArray, i: int, after_s: float) -> int | None:
    """The column ``after_s`` seconds after column ``i`` (None when the grid has none)."""
    j = int(np.argmin(np.abs(times - (times[i] + after_s))))
    return j if abs(times[j] - times[i] - after_s) <= _TIME_TOL else None


def horizon_completeness(
    grid: TrackGrid, mask: NDArray, past_s: float = 2.0, future_s: float = 6.0
) -> tuple[NDArray, NDArray]:
    """Whether each (agent, frame) of ``mask`` has a full past and a full future.

    Frames are the columns that have ``past_s`` of scene before them and ``future_s`` after, so the
    ends of the log never count as a gap.

    Args:
        grid: The grid.
        mask: (A, S) bool agent-frames to judge (e.g. :func:`near_ego`).
        past_s: Length of the past (the frame included).
        future_s: Length of the future.

    Returns:
        (M,) bool full past and (M,) bool full future, one entry per judged agent-frame.
    """
    times = grid.times
    past, future = [], []
    for i in range(grid.num_columns):
        if times[i] - times[0] < past_s - _TIME_TOL or times[-1] - times[i] < future_s - _TIME_TOL:
            continue
        rows = np.flatnonzero(mask[:, i])
        if not rows.size:
            continue
        p_cols = _columns_within(times, i, -past_s, 0.0)
        f_cols = _columns_within(times, i, 1e-9 + _TIME_TOL, future_s)
        past.append(grid.valid[np.ix_(rows, p_cols)].all(axis=1))
        future.append(grid.valid[np.ix_(rows, f_cols)].all(axis=1))
    if not past:
        return np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)
    return np.concatenate(past), np.concatenate(future)


@dataclass(frozen=True)
class Futures:
    """Prediction windows: an agent at a "now" column with a full future, and what it then does.

    Attributes:
        speed_now: (W,) speed at "now" (backward difference), m/s.
        max_speed: (W,) fastest speed over the future columns, m/s.
        end_speed: (W,) speed at the end of the future, m/s.
        heading_change: (W,) heading at the end minus at "now" (unwrapped along the columns), rad.
        cv_error: (W, H) distance between the constant-velocity extrapolation (velocity at "now")
            and the true position at each horizon, m.
        horizons_s: (H,) the horizons.
    """

    speed_now: NDArray
    max_speed: NDArray
    end_speed: NDArray
    heading_change: NDArray
    cv_error: NDArray
    horizons_s: NDArray

    @property
    def count(self) -> int:
        return int(self.speed_now.shape[0])


def futures(
    grid: TrackGrid,
    mask: NDArray,
    future_s: float = 6.0,
    horizons_s: tuple[float, ...] = (1.0, 3.0, 6.0),
) -> Futures:
    """The windows of the agent-frames of ``mask`` that have a velocity at "now" and a full future.

    Args:
        grid: The grid.
        mask: (A, S) bool candidate (agent, "now") pairs.
        future_s: Future length; every column in (now, now + future_s] must be valid.
        horizons_s: Constant-velocity error horizons (each must fall on a column).

    Returns:
        The windows, ordered by "now" column then agent row.
    """
    vel, v_ok, _ = _derivative(grid.positions, grid.valid, grid.times)
    speed = np.linalg.norm(vel, axis=-1)
    times = grid.times
    now_s, top, end, turn, errors = [], [], [], [], []
    for i in range(grid.num_columns):
        j_end = _column_at(times, i, future_s)
        cols = [_column_at(times, i, h) for h in horizons_s]
        if j_end is None or any(c is None for c in cols):
            continue
        f_cols = np.arange(i + 1, j_end + 1)
        rows = np.flatnonzero(mask[:, i] & v_ok[:, i] & grid.valid[:, f_cols].all(axis=1))
        if not rows.size:
            continue
        now_s.append(speed[rows, i])
        top.append(speed[np.ix_(rows, f_cols)].max(axis=1))
        end.append(speed[rows, j_end])
        steps = wrap_angle(np.diff(grid.headings[np.ix_(rows, np.arange(i, j_end + 1))], axis=1))
        turn.append(steps.sum(axis=1))
        err = []
        for c in cols:
            assert c is not None
            pred = grid.positions[rows, i] + vel[rows, i] * (times[c] - times[i])
            err.append(np.linalg.norm(pred - grid.positions[rows, c], axis=-1))
        errors.append(np.stack(err, axis=1))
    h = len(horizons_s)
    if not now_s:
        empty = np.zeros(0)
        return Futures(empty, empty, empty, empty, np.zeros((0, h)), np.asarray(horizons_s, dtype=float))
    return Futures(
        np.concatenate(now_s),
        np.concatenate(top),
        np.concatenate(end),
        np.concatenate(turn),
        np.concatenate(errors),
        np.asarray(horizons_s, dtype=float),
    )


def standing_throughout(f: Futures) -> NDArray:
    """(W,) bool: slower than ``MOVING_SPEED`` at "now" and over the whole future."""
    return np.maximum(f.speed_now, f.max_speed) < MOVING_SPEED


def starting_from_stop(f: Futures) -> NDArray:
    """(W,) bool: standing at "now" (< ``MOVING_SPEED``) and faster than ``CURVE_SPEED`` later."""
    return (f.speed_now < MOVING_SPEED) & (f.max_speed > CURVE_SPEED)


MANOEUVRES: tuple[str, ...] = ("straight", "left", "right", "stop")


def manoeuvres(f: Futures) -> NDArray:
    """(W,) int index into ``MANOEUVRES``: ``stop`` when standing at the end of the future, else
    ``left`` / ``right`` when the heading changes by more than ``TURN_DEG`` (left positive), else
    ``straight``."""
    turn = np.rad2deg(f.heading_change)
    out = np.where(turn > TURN_DEG, 1, np.where(turn < -TURN_DEG, 2, 0))
    return np.where(f.end_speed < MOVING_SPEED, 3, out).astype(np.int64)


def track_completeness(grid: TrackGrid, rows: NDArray) -> NDArray:
    """(R,) share of the grid's columns in which each agent of ``rows`` is valid."""
    return np.asarray(grid.valid[rows].mean(axis=1), dtype=np.float64)


@dataclass(frozen=True)
class LidarStats:
    """One LiDAR sweep's points, counted by range from the sensor (horizontal, x-y).

    Attributes:
        points: Points at least ``min_range_m`` from the sensor (returns off the ego itself and
            empty returns excluded, as the nuScenes devkit's ``remove_close(1.0)`` does).
        far_points: Of those, points beyond ``far_m``.
        max_range_m: Farthest point.
        high_share: Share of ``points`` higher than ``high_m`` above the ground (ego-frame z).
    """

    points: int
    far_points: int
    max_range_m: float
    high_share: float


def lidar_sweep_stats(
    lidar: NDArray,
    sensor_xy: tuple[float, float],
    min_range_m: float = 1.0,
    far_m: float = 40.0,
    high_m: float = 0.5,
) -> LidarStats:
    """Statistics of the newest sweep (time lag 0) of a ``SensorFrame.lidar``.

    Args:
        lidar: (P, 5) ego-frame x, y, z, intensity, time lag.
        sensor_xy: The LiDAR's x, y in the ego frame.
        min_range_m: Closer points are dropped.
        far_m: Range of the "far" count.
        high_m: Height of the "high" share (the ego frame's z = 0 is the ground).
    """
    pts = np.asarray(lidar, dtype=np.float64)
    pts = pts[pts[:, 4] <= 1e-6]
    r = np.hypot(pts[:, 0] - sensor_xy[0], pts[:, 1] - sensor_xy[1])
    keep = r >= min_range_m
    r, z = r[keep], pts[keep, 2]
    if not r.size:
        return LidarStats(0, 0, 0.0, float("nan"))
    return LidarStats(int(r.size), int((r > far_m).sum()), float(r.max()), float((z > high_m).mean()))


def mean_saturation(image: NDArray, size: tuple[int, int] | None = (112, 63)) -> float:
    """Mean HSV saturation of an RGB image in percent (0 grey ... 100 pure colour).

    Args:
        image: (H, W, 3) uint8.
        size: (width, height) the image is first box-filtered to (so images of any resolution are
            compared at one scale), or None to use it as it is.
    """
    rgb = np.asarray(image, dtype=np.uint8)
    if size is not None and (rgb.shape[1], rgb.shape[0]) != size:
        from PIL import Image

        rgb = np.asarray(Image.fromarray(rgb).resize(size, Image.Resampling.BOX))
    x = rgb.astype(np.float64)
    hi, lo = x.max(axis=-1), x.min(axis=-1)
    s = np.where(hi > 0, (hi - lo) / np.where(hi > 0, hi, 1.0), 0.0)
    return float(100.0 * s.mean())


def type_rows(grid: TrackGrid, agent_type: AgentType, include_ego: bool = False) -> NDArray:
    """(A,) bool: agents of ``agent_type`` (the ego excluded unless ``include_ego``)."""
    rows = grid.types == int(agent_type)
    if not include_ego:
        rows[grid.ego_index] = False
    return np.asarray(rows)


def annotated(grid: TrackGrid) -> NDArray:
    """(A,) bool: agents valid at one column at least (a dataset's tracks; the world also keeps
    agents its annotators never saw, valid nowhere)."""
    return np.asarray(grid.valid.any(axis=1))


def percentile(values: NDArray, q: float) -> float:
    """``np.percentile`` (linear) that gives NaN for no values."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    return float(np.percentile(v, q)) if v.size else float("nan")


def scene_bootstrap(
    statistic: Callable[[Sequence[int]], dict[str, float]],
    num_scenes: int,
    resamples: int,
    level: float = 0.9,
    seed: int = 0,
) -> dict[str, tuple[float, float]]:
    """Percentile-bootstrap intervals of statistics pooled over scenes, resampling whole scenes.

    The agents and windows of one scene share its roads, its traffic and its ego, so they are not
    independent samples: a value pooled from a few scenes is far less certain than its window
    count suggests. Here the scene is the resampled unit (``scipy.stats.bootstrap`` over the scene
    indices, ``method="percentile"``).

    Args:
        statistic: Scene indices (with repeats) -> named values pooled over those scenes. Every call
            must return the same keys.
        num_scenes: Scenes to resample from (at least 2).
        resamples: Bootstrap resamples (at least 1).
        level: Confidence level of the two-sided interval, in (0, 1).
        seed: Seed of the resampling.

    Returns:
        Per key, the (low, high) interval; NaN where a resample left the value undefined.
    """
    if num_scenes < 2 or resamples < 1 or not 0.0 < level < 1.0:
        raise ValueError(
            f"scene_bootstrap needs num_scenes >= 2, resamples >= 1 and 0 < level < 1; "
            f"got {num_scenes}, {resamples}, {level}"
        )
    keys = sorted(statistic(list(range(num_scenes))))

    def vector(idx: NDArray) -> NDArray:
        values = statistic([int(i) for i in idx])
        return np.array([values[k] for k in keys], dtype=np.float64)

    res = bootstrap(
        (np.arange(num_scenes),),
        vector,
        vectorized=False,
        n_resamples=resamples,
        confidence_level=level,
        method="percentile",
        random_state=seed,
    )
    lo, hi = (np.atleast_1d(b) for b in res.confidence_interval)
    return {k: (float(a), float(b)) for k, a, b in zip(keys, lo, hi, strict=True)}
