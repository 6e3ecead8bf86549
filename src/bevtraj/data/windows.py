"""Scene -> Sample: cut one (time, target) window out of a scene, in the target's frame.

A window at scene step ``t`` has past steps ``t-20 .. t`` (index 20 = "now") and future steps
``t+1 .. t+60``; steps outside the scene are invalid. Agents are the target (slot 0) and every
other agent with at least one valid past step, nearest to the target at "now" first; the ego is
always kept and its slot recorded. Velocities are backward differences of positions only, so the
past features never see a position after "now".
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bevtraj.conventions import (
    CAMERA_NAMES,
    CURRENT_INDEX,
    DT,
    FUTURE_STEPS,
    MAX_AGENTS,
    NUM_AGENT_FEATURES,
    PAST_STEPS,
    AgentFeature,
    AgentType,
)
from bevtraj.data.map_crop import VectorMapConfig, crop_vector_map
from bevtraj.data.schema import DataError, Sample, Scene, SensorFrame, Window
from bevtraj.data.vector_map import scene_map_of
from bevtraj.geometry import SE2
from bevtraj.typing import NDArray

F = AgentFeature
_TYPE_COLUMNS = {
    AgentType.VEHICLE: F.TYPE_VEHICLE,
    AgentType.PEDESTRIAN: F.TYPE_PEDESTRIAN,
    AgentType.CYCLIST: F.TYPE_CYCLIST,
    AgentType.OTHER: F.TYPE_OTHER,
}


def make_sample(
    scene: Scene,
    window: Window,
    max_agents: int = MAX_AGENTS,
    sensors: bool = True,
    labels: bool = True,
    vector_map: VectorMapConfig | None = None,
) -> Sample:
    """Build the :class:`Sample` of one window.

    Args:
        scene: The scene (A agents, T steps).
        window: Which step is "now" and which agent row is the target.
        max_agents: N, the number of agent slots (>= 1).
        sensors: Attach LiDAR and camera inputs when the scene has a sensor frame at "now".
        labels: Attach the BEV label raster when the scene has one at "now".
        vector_map: Attach the ``map_*`` tensors, cut from the scene's vector map as this config
            says (:mod:`bevtraj.data.map_crop`); None (the default) attaches no map.

    Returns:
        The sample; every trajectory is in the target frame (see :class:`Sample` for shapes).

    Raises:
        DataError: The window is outside the scene, the target is invalid at "now", the ego is
            invalid at "now", the sensor frame is malformed, or a vector map is asked for and the
            scene has none.
    """
    where = f"scene {scene.name!r} window (t={window.time_index}, target={window.target_index})"
    if max_agents < 1:
        raise DataError(f"{where}: max_agents must be >= 1, got {max_agents}")
    if window.scene != scene.name:
        raise DataError(f"{where}: window belongs to scene {window.scene!r}")
    t, target = window.time_index, window.target_index
    if not (0 <= t < scene.num_steps and 0 <= target < scene.num_agents):
        raise DataError(f"{where}: outside the scene ({scene.num_agents} agents, {scene.num_steps} steps)")
    valid = np.asarray(scene.valid, dtype=bool)
    if not valid[target, t]:
        raise DataError(f"{where}: the target {scene.agent_ids[target]!r} is not valid at 'now'")
    ego = scene.ego_index
    if not valid[ego, t]:
        raise DataError(f"{where}: the ego {scene.agent_ids[ego]!r} is not valid at 'now'")

    past_steps = np.arange(t - CURRENT_INDEX, t + 1)
    future_steps = np.arange(t + 1, t + 1 + FUTURE_STEPS)
    past_valid_all = _valid_at(valid, past_steps)  # (A, PAST_STEPS)

    slots = _select_agents(scene, t, target, past_valid_all, max_agents)
    ego_slot = int(np.flatnonzero(slots == ego)[0]) if ego in slots else -1
    n_real = len(slots)

    target_world = SE2(
        float(scene.positions[target, t, 0]),
        float(scene.positions[target, t, 1]),
        float(scene.headings[target, t]),
    )
    world_to_target = target_world.inverse()
    ego_world = SE2(
        float(scene.positions[ego, t, 0]), float(scene.positions[ego, t, 1]), float(scene.headings[ego, t])
    )
    target_to_ego = ego_world.inverse() @ target_world

    # Positions and velocities of the chosen agents over t-21 .. t+60 (one step before the past
    # window so the first past step has its own backward difference).
    span = np.arange(t - CURRENT_INDEX - 1, t + 1 + FUTURE_STEPS)
    span_valid = _valid_at(valid[slots], span)
    span_pos = _take_steps(np.asarray(scene.positions, dtype=np.float64)[slots], span)
    span_pos = np.where(span_valid[..., None], span_pos, 0.0)
    span_time = _span_times(np.asarray(scene.timestamps, dtype=np.float64), span)
    now_in_span = CURRENT_INDEX + 1
    span_vel = backward_velocities(span_pos, span_valid, span_time, now_in_span)

    past = slice(1, 1 + PAST_STEPS)
    fut = slice(1 + PAST_STEPS, None)
    pos_t = world_to_target.apply_points(span_pos)
    vel_t = world_to_target.apply_vectors(span_vel)
    heading_rel = _take_steps(np.asarray(scene.headings, dtype=np.float64)[slots], past_steps)
    heading_rel = heading_rel - target_world.theta

    n = max_agents
    agents_past = np.zeros((n, PAST_STEPS, NUM_AGENT_FEATURES), dtype=np.float32)
    pv = span_valid[:, past]
    feats = agents_past[:n_real]
    feats[..., F.X] = pos_t[:, past, 0]
    feats[..., F.Y] = pos_t[:, past, 1]
    feats[..., F.LENGTH : F.HEIGHT + 1] = np.asarray(scene.sizes, dtype=np.float64)[slots, None, :]
    feats[..., F.SIN_HEADING] = np.sin(heading_rel)
    feats[..., F.COS_HEADING] = np.cos(heading_rel)
    feats[..., F.VX] = vel_t[:, past, 0]
    feats[..., F.VY] = vel_t[:, past, 1]
    types = np.asarray(scene.agent_types, dtype=np.int64)[slots]
    for code, column in _TYPE_COLUMNS.items():
        feats[types == code, :, column] = 1.0
    feats[0, :, F.IS_TARGET] = 1.0
    if ego_slot >= 0:
        feats[ego_slot, :, F.IS_EGO] = 1.0
    feats[..., F.TIME_OFFSET] = (np.arange(PAST_STEPS) - CURRENT_INDEX) * DT
    feats[~pv] = 0.0

    agents_past_valid = np.zeros((n, PAST_STEPS), dtype=bool)
    agents_past_valid[:n_real] = pv
    agents_future = np.zeros((n, FUTURE_STEPS, 4), dtype=np.float32)
    fv = span_valid[:, fut]
    agents_future[:n_real, :, 0:2] = pos_t[:, fut]
    agents_future[:n_real, :, 2:4] = vel_t[:, fut]
    agents_future[:n_real][~fv] = 0.0
    agents_future_valid = np.zeros((n, FUTURE_STEPS), dtype=bool)
    agents_future_valid[:n_real] = fv
    future_keyframe = _valid_at(np.asarray(scene.keyframe, dtype=bool)[None], future_steps)[0] & fv[0]

    agent_ids = tuple(scene.agent_ids[i] for i in slots) + ("",) * (n - n_real)
    agent_types = np.full(n, int(AgentType.OTHER), dtype=np.int64)
    agent_types[:n_real] = types
    agent_mask = np.zeros(n, dtype=bool)
    agent_mask[:n_real] = True

    sample = Sample(
        sample_id=f"{scene.name}/{t}/{scene.agent_ids[target]}",
        scene=scene.name,
        time_index=t,
        target_id=scene.agent_ids[target],
        agent_ids=agent_ids,
        agent_types=agent_types,
        agent_mask=agent_mask,
        ego_slot=ego_slot,
        agents_past=agents_past,
        agents_past_valid=agents_past_valid,
        agents_future=agents_future,
        agents_future_valid=agents_future_valid,
        future_keyframe=future_keyframe,
        target_to_ego=target_to_ego.as_array(),
        target_world=target_world.as_array(),
        tags=frozenset(scene.tags),
    )
    if sensors and t in scene.sensors:
        _attach_sensors(sample, scene.sensors[t], where)
    if labels and t in scene.bev_labels:
        sample.bev_labels = np.asarray(scene.bev_labels[t], dtype=np.uint8)
    if vector_map is not None:
        scene_map = scene_map_of(scene)
        if scene_map is None:
            raise DataError(f"{where}: a vector map was asked for but {scene.source} scenes carry none")
        for name, value in crop_vector_map(scene_map, ego_world, target_world, vector_map).items():
            setattr(sample, name, value)
    return sample


def windows_at(scene: Scene, time_index: int, agents: Sequence[str] | None = None) -> list[Window]:
    """The windows of chosen agents at one scene step (the scene-level "every agent" query).

    Args:
        scene: The scene (A agents, T steps).
        time_index: Scene step of "now"; it needs the full 2 s history inside the scene
            (``time_index >= CURRENT_INDEX``) and may be any step up to the last.
        agents: Agent ids to predict, in this order (None: every agent valid at "now", ego included,
            in the scene's order).

    Returns:
        One :class:`Window` per agent.

    Raises:
        DataError: A time index outside the scene or without a full history, an unknown agent id,
            an agent not valid at "now", or no agent to predict.
    """
    where = f"scene {scene.name!r}"
    t = int(time_index)
    if not 0 <= t < scene.num_steps:
        raise DataError(f"{where}: time index {t} is outside the scene (0..{scene.num_steps - 1})")
    if t < CURRENT_INDEX:
        raise DataError(
            f"{where}: time index {t} has no full history (only {t * DT:.1f} s of the "
            f"{CURRENT_INDEX * DT:.1f} s past lies inside the scene); use a time index >= {CURRENT_INDEX}"
        )
    valid = np.asarray(scene.valid, dtype=bool)[:, t]
    if agents is None:
        rows = [int(i) for i in np.flatnonzero(valid)]
    else:
        index = {agent: i for i, agent in enumerate(scene.agent_ids)}
        unknown = [a for a in agents if a not in index]
        if unknown:
            raise DataError(f"{where}: no agent {unknown[0]!r} (of {len(unknown)} unknown ids)")
        rows = [index[a] for a in agents]
        absent = [scene.agent_ids[i] for i in rows if not valid[i]]
        if absent:
            raise DataError(f"{where}: agent {absent[0]!r} is not valid at time index {t}")
    if not rows:
        raise DataError(f"{where}: no agent to predict at time index {t}")
    return [Window(scene.name, t, i) for i in rows]


def backward_velocities(positions: NDArray, valid: NDArray, times: NDArray, now: int) -> NDArray:
    """Backward-difference velocities that never look past ``now`` for steps up to ``now``.

    ``v[k] = (p[k] - p[k-1]) / (t[k] - t[k-1])`` when steps k and k-1 are both valid. At the first
    valid step of a run, the next step's backward difference is copied when that step is valid
    and not a past step looking beyond ``now`` (``k + 1 <= now``, or k itself in the future);
    otherwise the velocity is 0. Invalid steps get 0.

    Args:
        positions: (A, S, 2) positions (any frame; undefined where invalid).
        valid: (A, S) bool.
        times: (S,) seconds, strictly increasing.
        now: Index of "now" along S.

    Returns:
        (A, S, 2) float64 velocities in the frame of ``positions`` (metres / second).
    """
    pos = np.where(valid[..., None], positions, 0.0).astype(np.float64)
    s = pos.shape[1]
    vel = np.zeros_like(pos)
    if s < 2:
        return vel
    pair = valid[:, 1:] & valid[:, :-1]
    diff = (pos[:, 1:] - pos[:, :-1]) / np.diff(times)[None, :, None]
    vel[:, 1:] = np.where(pair[..., None], diff, 0.0)
    first = valid.copy()
    first[:, 1:] &= ~valid[:, :-1]
    steps = np.arange(s)
    may_copy = (steps[:-1] + 1 <= now) | (steps[:-1] > now)
    copy = first[:, :-1] & pair & may_copy[None, :]
    vel[:, :-1] = np.where(copy[..., None], vel[:, 1:], vel[:, :-1])
    return vel


def _select_agents(scene: Scene, t: int, target: int, past_valid: NDArray, max_agents: int) -> NDArray:
    """Agent rows for the N slots: the target, then the others nearest first, the ego kept."""
    candidates = np.flatnonzero(past_valid.any(axis=1))
    candidates = candidates[candidates != target]
    # Reference position: "now" when valid there, otherwise the last valid past step.
    last = PAST_STEPS - 1 - np.argmax(past_valid[candidates, ::-1], axis=1)
    steps = t - CURRENT_INDEX + last
    ref = np.asarray(scene.positions, dtype=np.float64)[candidates, steps]
    dist = np.linalg.norm(ref - np.asarray(scene.positions[target, t], dtype=np.float64), axis=1)
    invalid_now = ~past_valid[candidates, CURRENT_INDEX]
    order = np.lexsort((candidates, dist, invalid_now))
    slots = np.concatenate(([target], candidates[order]))[:max_agents].astype(np.int64)
    ego = scene.ego_index
    if ego not in slots and past_valid[ego].any() and max_agents >= 2:
        slots[-1] = ego
    return slots


def _valid_at(valid: NDArray, steps: NDArray) -> NDArray:
    """(A, len(steps)) validity with steps outside the scene invalid."""
    inside = (steps >= 0) & (steps < valid.shape[1])
    out = np.zeros((valid.shape[0], len(steps)), dtype=bool)
    out[:, inside] = valid[:, steps[inside]]
    return out


def _take_steps(values: NDArray, steps: NDArray) -> NDArray:
    """``values[:, steps]`` with steps outside the scene filled with 0."""
    inside = (steps >= 0) & (steps < values.shape[1])
    out = np.zeros((values.shape[0], len(steps), *values.shape[2:]), dtype=np.float64)
    out[:, inside] = values[:, steps[inside]]
    return out


def _span_times(timestamps: NDArray, steps: NDArray) -> NDArray:
    """Timestamps of ``steps``, extrapolated at DT outside the scene (those steps are invalid)."""
    clipped = np.clip(steps, 0, len(timestamps) - 1)
    return timestamps[clipped] + (steps - clipped) * DT


def _attach_sensors(sample: Sample, frame: SensorFrame, where: str) -> None:
    """Fill the sample's LiDAR and camera fields from one sensor frame."""
    sample.lidar = np.asarray(frame.lidar, dtype=np.float32)
    if not frame.cameras:
        return
    by_name = {cam.name: cam for cam in frame.cameras}
    unknown = set(by_name) - set(CAMERA_NAMES)
    if unknown:
        raise DataError(f"{where}: unknown camera names {sorted(unknown)}; expected {CAMERA_NAMES}")
    sizes = {cam.image.shape for cam in frame.cameras}
    if len(sizes) != 1:
        raise DataError(f"{where}: cameras have different image sizes {sorted(sizes)}")
    h, w, _ = next(iter(sizes))
    v = len(CAMERA_NAMES)
    images = np.zeros((v, 3, h, w), dtype=np.uint8)
    intrinsics = np.tile(np.eye(3, dtype=np.float32), (v, 1, 1))
    cam_to_ego = np.tile(np.eye(4, dtype=np.float32), (v, 1, 1))
    camera_valid = np.zeros(v, dtype=bool)
    for i, name in enumerate(CAMERA_NAMES):
        cam = by_name.get(name)
        if cam is None:
            continue
        images[i] = np.transpose(cam.image, (2, 0, 1))
        intrinsics[i] = cam.intrinsics
        cam_to_ego[i] = cam.cam_to_ego
        camera_valid[i] = True
    sample.images = images
    sample.intrinsics = intrinsics
    sample.cam_to_ego = cam_to_ego
    sample.camera_valid = camera_valid
