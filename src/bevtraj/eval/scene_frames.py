"""Every agent of a scene frame predicted at once: the inputs of the scene-level protocols.

A *frame* is a (scene, "now") pair of a source's split: every distinct "now" of the source's
windows (its sensor or keyframe steps). The frame's *actors* are the agents of ``types`` (the ego
too with ``include_ego``) valid at "now" inside the square of half side ``range_m`` around the ego.
Each actor becomes a prediction window of its own (slot 0 = the actor, its neighbours the nearest
agents, exactly as in training and in the per-agent protocols); the windows of a scene's frames are
predicted in batches. Predictions and ground truth are moved from each actor's target frame into
the ego frame at "now", the one frame of the scene-level metrics.

The inputs may come from a *view* of the scene (``views``): the ground truth itself (GT histories)
or the tracks a tracker reports (:mod:`bevtraj.sim.tracking`,
:mod:`bevtraj.data.tracker_output`); the ground truth of every frame always comes from the true scene.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from bevtraj.conventions import BEV_RANGE_M, FUTURE_STEPS, AgentType
from bevtraj.data.collate import collate_samples
from bevtraj.data.schema import DataError, Scene, Window
from bevtraj.data.sources.base import Source
from bevtraj.data.windows import make_sample
from bevtraj.geometry import SE2, se2_apply
from bevtraj.prediction import Predictor, agent_slots
from bevtraj.typing import NDArray

View = Callable[[Scene], Scene]
"""A scene -> the scene the predictor sees (identity for ground-truth histories)."""


@dataclass(frozen=True)
class ActorSelection:
    """Which agents of a frame are predicted (see the module docstring).

    Attributes:
        range_m: Half side of the square around the ego (metres, ego frame at "now").
        types: Agent types predicted (``AgentType`` codes).
        include_ego: Predict the ego too (it is one of the scene's actors).
    """

    range_m: float = BEV_RANGE_M
    types: tuple[int, ...] = (int(AgentType.VEHICLE), int(AgentType.PEDESTRIAN), int(AgentType.CYCLIST))
    include_ego: bool = True

    def actors(self, scene: Scene, t: int) -> NDArray:
        """Rows of the actors of ``scene`` at step ``t`` (ascending)."""
        e = scene.ego_index
        xy = _ego_frame(scene, t).apply_points(np.asarray(scene.positions, dtype=np.float64)[:, t])
        near = (np.abs(xy) < self.range_m).all(axis=1)
        kinds = np.isin(np.asarray(scene.agent_types, dtype=np.int64), self.types)
        rows = np.asarray(scene.valid, dtype=bool)[:, t] & near & kinds
        rows[e] = self.include_ego and bool(scene.valid[e, t])
        return np.flatnonzero(rows)


@dataclass
class FrameTruth:
    """The ground truth of every agent of a frame (all of its A agents), in the ego frame at "now".

    Attributes:
        ids: A agent ids.
        types: (A,) ``AgentType`` codes.
        is_ego: (A,) bool.
        future: (A, T, 2) positions at "now" + 1 .. 60 (0 where invalid).
        future_valid: (A, T) bool.
        future_heading: (A, T) headings (0 where invalid).
        sizes: (A, 2) length, width.
        xy: (A, 2) positions at "now" (0 where invalid).
        heading: (A,) headings at "now".
        valid_now: (A,) bool.
    """

    ids: tuple[str, ...]
    types: NDArray
    is_ego: NDArray
    future: NDArray
    future_valid: NDArray
    future_heading: NDArray
    sizes: NDArray
    xy: NDArray
    heading: NDArray
    valid_now: NDArray


@dataclass
class FramePrediction:
    """Every actor of one frame predicted, in the ego frame at "now" (M actors, K modes, T steps).

    Attributes:
        scene: Scene name.
        time_index: Step of "now".
        tags: The scene's tags.
        ids: M actor ids (of the view's scene: tracker ids for perceived views).
        types: (M,) ``AgentType`` codes (as the view reports them).
        is_ego: (M,) bool.
        trajs: (M, K, T, 2) predicted means.
        probs: (M, K) mode probabilities.
        sizes: (M, 2) length, width (as the view reports them).
        xy: (M, 2) positions at "now" (the view's).
        heading: (M,) headings at "now" (the view's).
        truth: The frame's ground truth.
        truth_rows: (M,) int64 row of each actor in ``truth`` (same id), -1 when it has none.
    """

    scene: str
    time_index: int
    tags: frozenset[str]
    ids: tuple[str, ...]
    types: NDArray
    is_ego: NDArray
    trajs: NDArray
    probs: NDArray
    sizes: NDArray
    xy: NDArray
    heading: NDArray
    truth: FrameTruth
    truth_rows: NDArray


def frame_truth(scene: Scene, t: int) -> FrameTruth:
    """Every agent's ground truth at "now" = ``t``, in the ego frame (see :class:`FrameTruth`).

    Raises:
        DataError: When the scene has no full 6 s future after ``t``.
    """
    if t + FUTURE_STEPS >= scene.num_steps:
        raise DataError(f"scene {scene.name!r}: frame t={t} has no full {FUTURE_STEPS}-step future")
    to_ego = _ego_frame(scene, t)
    valid = np.asarray(scene.valid, dtype=bool)
    span = slice(t + 1, t + 1 + FUTURE_STEPS)
    pos = to_ego.apply_points(np.asarray(scene.positions, dtype=np.float64)[:, span])
    head = to_ego.apply_headings(np.asarray(scene.headings, dtype=np.float64)[:, span])
    fv = valid[:, span]
    now = valid[:, t]
    e = np.zeros(scene.num_agents, dtype=bool)
    e[scene.ego_index] = True
    return FrameTruth(
        ids=scene.agent_ids,
        types=np.asarray(scene.agent_types, dtype=np.int64),
        is_ego=e,
        future=np.where(fv[..., None], pos, 0.0),
        future_valid=fv,
        future_heading=np.where(fv, head, 0.0),
        sizes=np.asarray(scene.sizes, dtype=np.float64)[:, :2],
        xy=np.where(
            now[:, None], to_ego.apply_points(np.asarray(scene.positions, dtype=np.float64)[:, t]), 0.0
        ),
        heading=np.where(now, to_ego.apply_headings(np.asarray(scene.headings, dtype=np.float64)[:, t]), 0.0),
        valid_now=now,
    )


def predict_frames(
    predictor: Predictor,
    source: Source,
    split: str,
    views: Mapping[str, View],
    *,
    selection: ActorSelection | None = None,
    batch_size: int = 32,
    max_agents: int | None = None,
    device: str | torch.device = "cpu",
    progress: bool = True,
) -> tuple[dict[str, list[FramePrediction]], list[str]]:
    """Predict every actor of every frame of ``split`` once per view.

    Args:
        predictor: ``predict(batch) -> Prediction`` (sensors loaded unless ``uses_sensors`` is False;
            the map crop its optional ``vector_map`` config names is attached).
        source: The dataset adapter.
        split: Split name.
        views: View name -> scene transform (e.g. ``{"gt_hist": lambda s: s}``).
        selection: Which agents are actors (default :class:`ActorSelection`).
        batch_size: Windows per forward.
        max_agents: Agent slots per window (None: the predictor's own,
            :func:`~bevtraj.prediction.agent_slots`).
        device: Where the batches go.
        progress: Show a progress bar over the scenes.

    Returns:
        ``(frames, skipped)``: per view the frames in scene / time order, and the messages of
        scenes skipped for bad data (:class:`DataError`).
    """
    sel = selection or ActorSelection()
    sensors = bool(getattr(predictor, "uses_sensors", True))
    slots = agent_slots(predictor, max_agents)
    out: dict[str, list[FramePrediction]] = {name: [] for name in views}
    skipped: list[str] = []
    names = source.scene_names(split)
    for name in tqdm(names, desc=f"scene frames {source.name}/{split}", unit="scene", disable=not progress):
        try:
            scene = source.load_scene(name)
            times = sorted({w.time_index for w in source.windows(scene, split)})
            times = [t for t in times if t + FUTURE_STEPS < scene.num_steps]
            truths = {t: frame_truth(scene, t) for t in times}
            for view_name, view in views.items():
                seen = view(scene)
                out[view_name] += _predict_scene(
                    predictor, seen, truths, sel, sensors, batch_size, slots, device
                )
        except DataError as err:
            skipped.append(str(err))
    if skipped:
        warnings.warn(
            f"scene frames {source.name}/{split}: skipped {len(skipped)} of {len(names)} scenes with bad "
            f"data: {'; '.join(skipped[:3])}",
            stacklevel=2,
        )
    return out, skipped


def _predict_scene(
    predictor: Predictor,
    scene: Scene,
    truths: dict[int, FrameTruth],
    sel: ActorSelection,
    sensors: bool,
    batch_size: int,
    max_agents: int,
    device: str | torch.device,
) -> list[FramePrediction]:
    """The frames of one (viewed) scene: every actor's window, predicted in batches."""
    jobs = [(t, int(row)) for t in truths for row in sel.actors(scene, t)]
    maps = getattr(predictor, "vector_map", None)  # a map-based predictor's crop (None: no map)
    trajs: list[NDArray] = []
    probs: list[NDArray] = []
    poses: list[NDArray] = []
    with torch.no_grad():
        for i in range(0, len(jobs), batch_size):
            samples = [
                make_sample(scene, Window(scene.name, t, row), max_agents, sensors=sensors, vector_map=maps)
                for t, row in jobs[i : i + batch_size]
            ]
            batch = collate_samples(samples)
            pred = predictor.predict(batch.to(device))
            pose = batch.target_to_ego.double()
            means = pred.trajs[..., :2].detach().double().cpu()
            if means.ndim != 4 or means.shape[0] != len(samples) or means.shape[2] != FUTURE_STEPS:
                raise ValueError(
                    f"predictor returned trajs of shape {tuple(pred.trajs.shape)}, expected "
                    f"({len(samples)}, K, {FUTURE_STEPS}, 5)"
                )
            trajs.append(se2_apply(pose, means).numpy())
            probs.append(pred.probs.detach().double().cpu().numpy())
            poses.append(np.stack([s.target_to_ego for s in samples]))
    frames = []
    start = 0
    all_trajs = np.concatenate(trajs) if trajs else np.zeros((0, 1, FUTURE_STEPS, 2))
    all_probs = np.concatenate(probs) if probs else np.zeros((0, 1))
    all_poses = np.concatenate(poses) if poses else np.zeros((0, 3))
    types = np.asarray(scene.agent_types, dtype=np.int64)
    sizes = np.asarray(scene.sizes, dtype=np.float64)[:, :2]
    for t, truth in truths.items():
        rows = np.array([row for tt, row in jobs if tt == t], dtype=np.int64)
        end = start + len(rows)
        ids = tuple(scene.agent_ids[r] for r in rows)
        index = {aid: i for i, aid in enumerate(truth.ids)}
        frames.append(
            FramePrediction(
                scene=scene.name,
                time_index=t,
                tags=frozenset(scene.tags),
                ids=ids,
                types=types[rows],
                is_ego=rows == scene.ego_index,
                trajs=all_trajs[start:end],
                probs=all_probs[start:end],
                sizes=sizes[rows],
                xy=all_poses[start:end, :2],
                heading=all_poses[start:end, 2],
                truth=truth,
                truth_rows=np.array([index.get(aid, -1) for aid in ids], dtype=np.int64),
            )
        )
        start = end
    return frames


def _ego_frame(scene: Scene, t: int) -> SE2:
    """World -> ego frame at step ``t``."""
    e = scene.ego_index
    return SE2(
        float(scene.positions[e, t, 0]), float(scene.positions[e, t, 1]), float(scene.headings[e, t])
    ).inverse()
