"""Default target selection: which (time, agent) pairs of a scene become prediction windows."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from bevtraj.conventions import CURRENT_INDEX, FUTURE_STEPS, PAST_STEPS, AgentType
from bevtraj.data.schema import Scene, Window


def select_windows(
    scene: Scene,
    *,
    types: Iterable[AgentType | int] = (AgentType.VEHICLE,),
    stride: int = 1,
    require_full_future: bool = True,
    min_past_valid: int = 1,
    keyframes_only: bool = False,
    include_ego: bool = False,
    min_future_valid: int = 1,
    min_moving_distance: float = 0.0,
) -> list[Window]:
    """Windows of every agent of the given types at the chosen "now" steps.

    A window (t, agent) is kept when the agent is valid at t, has at least ``min_past_valid`` valid
    steps among t-20 .. t, and its future t+1 .. t+60 is fully valid (``require_full_future``) or
    has at least ``min_future_valid`` valid steps. The ego (scene.ego_index) must also be valid at
    t, because the sample is placed in its frame.

    Args:
        scene: The scene.
        types: Agent types that may be targets.
        stride: Candidate "now" steps are every ``stride``-th step (of the keyframes when
            ``keyframes_only``).
        require_full_future: Keep only windows with all 60 future steps valid (and inside the scene).
        min_past_valid: Minimum number of valid past steps, "now" included (1 .. 21).
        keyframes_only: "now" must be a real measurement (``scene.keyframe``), e.g. nuScenes 2 Hz
            keyframes, so that every 5th future step is a real keyframe too.
        include_ego: Whether the ego itself may be a target.
        min_future_valid: Minimum number of valid future steps when ``require_full_future`` is False.
        min_moving_distance: Minimum path length (metres) of the agent's whole track in the scene
            (ScenarioNet's ``moving_distance``; the authors' AV2 selection uses 6 m), which drops
            parked vehicles.

    Returns:
        Windows sorted by time, then agent row.

    Raises:
        ValueError: On a stride < 1 or a ``min_past_valid`` outside 1 .. 21.
    """
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    if not 1 <= min_past_valid <= PAST_STEPS:
        raise ValueError(f"min_past_valid must be in 1..{PAST_STEPS}, got {min_past_valid}")
    valid = np.asarray(scene.valid, dtype=bool)
    num_steps = scene.num_steps
    times = np.arange(num_steps)
    if keyframes_only:
        times = times[np.asarray(scene.keyframe, dtype=bool)]
    times = times[::stride]
    times = times[valid[scene.ego_index, times]]
    if require_full_future:
        times = times[times + FUTURE_STEPS < num_steps]

    wanted = {int(v) for v in types}
    rows = np.flatnonzero(np.isin(np.asarray(scene.agent_types, dtype=np.int64), list(wanted)))
    if not include_ego:
        rows = rows[rows != scene.ego_index]
    if min_moving_distance > 0:
        rows = rows[track_path_length(scene, rows) >= min_moving_distance]
    if len(rows) == 0 or len(times) == 0:
        return []

    # Cumulative counts give past / future valid counts of every (agent, time) at once.
    counts = np.concatenate((np.zeros((len(rows), 1), dtype=np.int64), np.cumsum(valid[rows], axis=1)), 1)
    past_lo = np.clip(times - CURRENT_INDEX, 0, None)
    past_count = counts[:, times + 1] - counts[:, past_lo]
    fut_hi = np.clip(times + 1 + FUTURE_STEPS, None, num_steps)
    fut_count = counts[:, fut_hi] - counts[:, times + 1]
    keep = valid[rows][:, times] & (past_count >= min_past_valid)
    keep &= fut_count >= (FUTURE_STEPS if require_full_future else min_future_valid)
    agent_idx, time_idx = np.nonzero(keep)
    order = np.lexsort((rows[agent_idx], times[time_idx]))
    return [Window(scene.name, int(times[time_idx[i]]), int(rows[agent_idx[i]])) for i in order]


def ego_windows(scene: Scene, windows: Sequence[Window]) -> list[Window]:
    """The ego as a target at every "now" of ``windows`` where it has a full 6 s future (Table XIII).

    Frames whose windows already include the ego get no second ego window.

    Args:
        scene: The scene.
        windows: A source's windows of this scene.

    Returns:
        The extra ego windows, sorted by time.
    """
    ego = scene.ego_index
    valid = np.asarray(scene.valid, dtype=bool)[ego]
    have = {w.time_index for w in windows if w.target_index == ego}
    out = []
    for t in sorted({w.time_index for w in windows} - have):
        if t + FUTURE_STEPS < scene.num_steps and valid[t] and valid[t + 1 : t + 1 + FUTURE_STEPS].all():
            out.append(Window(scene.name, t, ego))
    return out


def track_path_length(scene: Scene, rows: np.ndarray, *, join_gaps: bool = False) -> np.ndarray:
    """(len(rows),) path length in metres of each track.

    Args:
        scene: The scene.
        rows: Agent rows.
        join_gaps: False sums only steps between consecutive valid positions; True joins the valid
            positions straight across gaps (ScenarioNet's ``moving_distance``, used for AV2).
    """
    pos = np.asarray(scene.positions, dtype=np.float64)[rows]
    valid = np.asarray(scene.valid, dtype=bool)[rows]
    if join_gaps:
        return np.array([_polyline_length(p[v]) for p, v in zip(pos, valid, strict=True)], dtype=np.float64)
    step = np.linalg.norm(np.diff(pos, axis=1), axis=-1)
    return np.where(valid[:, 1:] & valid[:, :-1], step, 0.0).sum(axis=1)


def _polyline_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0
