"""The scene-level protocols: joint worlds (paper Table X) and future occupancy (Table III).

``scene``: every actor of every frame (:mod:`bevtraj.eval.scene_frames`) is predicted, the modes are
assembled into S = 6 joint worlds twice, with the paper's matching (:func:`assemble_worlds`,
"after matching") and independently by rank (:func:`independent_worlds`, "before matching"), and
scored with avgMinADE6, avgMinFDE6, ActorMR, ActorCR (1.0 m) and NodeCR (1.6 m, L = 2)
(:mod:`bevtraj.eval.scene_metrics`). Scored actors are those with a full 6 s ground-truth future;
every actor's prediction counts in the collision rates. A predictor with K < S modes fills the worlds
by repeating its modes (:func:`repeat_modes`): its worlds then coincide.

``occupancy``: the multi-agent predictions of the occupancy types (vehicles and cyclists: nuScenes'
``vehicle.*``, what FIERY / UniAD score; the ego left out) become future occupancy grids over
100 x 100 m by the deterministic rule of :mod:`bevtraj.eval.occupancy`, against the ground-truth
occupancy of every agent of those types (also those not yet visible "now"). Two rows: ``gt_hist``
(the predictor sees the ground-truth histories) and ``perceived`` (it sees tracked histories: the
tracking-error model on the embedded world, or a real tracker's output with ``tracks``).

Both protocols are also reported per scenario tag. A source that cannot serve a protocol is refused
before any work (:func:`check_scene_protocols`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bevtraj.conventions import AgentType
from bevtraj.data.schema import DataError, Scene
from bevtraj.data.sources.base import Source
from bevtraj.data.tracker_output import TrackerOutput
from bevtraj.eval.multiworld import WorldAssemblyConfig, assemble_worlds, independent_worlds, repeat_modes
from bevtraj.eval.occupancy import OccupancyConfig, OccupancyIoU, gt_occupancy, predicted_occupancy
from bevtraj.eval.scene_frames import ActorSelection, FramePrediction, FrameTruth, View, predict_frames
from bevtraj.eval.scene_metrics import SceneCounts, aggregate_scene_counts, scene_counts
from bevtraj.prediction import Predictor
from bevtraj.sim.tracking import TrackingErrorModel, perceive

SCENE_PROTOCOLS: tuple[str, ...] = ("scene", "occupancy")
GT_HIST = "gt_hist"
PERCEIVED = "perceived"


@dataclass(frozen=True)
class SceneEvalConfig:
    """Settings of the scene-level protocols.

    Attributes:
        actors: Which agents of a frame are predicted.
        worlds: The joint-world assignment (S, weights, thresholds).
        occupancy: Grid, horizons and mode rule of the occupancy conversion.
        occupancy_types: Agent types drawn into the occupancy grids.
    """

    actors: ActorSelection = field(default_factory=ActorSelection)
    worlds: WorldAssemblyConfig = field(default_factory=WorldAssemblyConfig)
    occupancy: OccupancyConfig = field(default_factory=OccupancyConfig)
    occupancy_types: tuple[int, ...] = (int(AgentType.VEHICLE), int(AgentType.CYCLIST))


def check_scene_protocols(source: Source, protocols: Sequence[str], config: SceneEvalConfig) -> None:
    """Refuse, in one line, a scene-level protocol that ``source`` cannot serve.

    Raises:
        DataError: ``scene`` / ``occupancy`` on a source whose scenes do not hold every agent, or
            ``occupancy`` on a source without a BEV extent covering the occupancy grid.
    """
    unknown = [p for p in protocols if p not in SCENE_PROTOCOLS]
    if unknown:
        raise DataError(f"unknown scene protocol(s) {unknown}; choose from {', '.join(SCENE_PROTOCOLS)}")
    for name in protocols:
        if not source.all_agents:
            raise DataError(
                f"source {source.name!r} cannot serve --protocol {name}: its scenes hold only the "
                "prediction targets, not every agent around the ego"
            )
    if "occupancy" in protocols:
        need = config.occupancy.grid.range_m
        extent = source.bev_extent_m
        if extent is None or extent < need:
            what = "no BEV extent (trajectory-only)" if extent is None else f"a BEV extent of +-{extent:g} m"
            raise DataError(
                f"source {source.name!r} cannot serve --protocol occupancy: it has {what}, and occupancy is "
                f"scored over the {2 * need:g} x {2 * need:g} m BEV around the ego"
            )


def perception_for(
    source: Source, split: str, tracks: str | Path | None = None, tracking: TrackingErrorModel | None = None
) -> tuple[View | None, str]:
    """Where the perceived histories come from: a tracker's file, the sim's error model, or nowhere.

    Returns:
        The view (None when the source has neither) and a one-line description for reports.

    Raises:
        DataError: A bad tracks file, or one that lacks scenes of the split (checked before any work).
    """
    if tracks is not None:
        output = TrackerOutput(tracks)
        output.check_scenes(source.scene_names(split))
        return output.perceive, f"tracker output {tracks}"
    if source.name == "sim":
        model = tracking or TrackingErrorModel()
        return (lambda scene: perceive(scene, model)), f"sim tracking-error model ({model.describe()})"
    return None, "none: perceived histories need a tracker output (--tracks FILE) on this source"


def evaluate_scenes(
    predictor: Predictor,
    source: Source,
    split: str,
    protocols: Sequence[str] = ("scene",),
    *,
    config: SceneEvalConfig | None = None,
    tracks: str | Path | None = None,
    tracking: TrackingErrorModel | None = None,
    batch_size: int = 32,
    max_agents: int | None = None,
    device: str | torch.device = "cpu",
    progress: bool = True,
) -> dict[str, Any]:
    """Run the scene-level ``protocols`` (see the module docstring) on ``source``'s ``split``.

    Args:
        predictor: Any predictor.
        source: The dataset adapter.
        split: Split name.
        protocols: Any of ``scene``, ``occupancy``.
        config: Actor selection, world assembly and occupancy settings.
        tracks: A tracker's output (:mod:`bevtraj.data.tracker_output`) for the perceived row.
        tracking: The sim's tracking-error parameters (default :class:`TrackingErrorModel`).
        batch_size: Windows per forward.
        max_agents: Agent slots per window (None: the predictor's own, as in ``evaluate``).
        device: Where the batches go.
        progress: Show progress bars.

    Returns:
        ``{"num_frames", "num_skipped_scenes", "protocols": {"scene": {"matched": {...},
        "independent": {...}, "num_frames", "num_scored_actors"}, "occupancy": {"gt_hist": {...},
        "perceived": {...}, "num_frames", "perception"}}, "slices": {tag: {"num_frames", "protocols"}}}``.

    Raises:
        DataError: A protocol the source cannot serve (before any work), or no frame to score.
    """
    cfg = config or SceneEvalConfig()
    check_scene_protocols(source, protocols, cfg)
    source.check_split(split)
    views: dict[str, View] = {GT_HIST: _identity}
    perception, described = None, ""
    if "occupancy" in protocols:
        perception, described = perception_for(source, split, tracks, tracking)
        if perception is not None:
            views[PERCEIVED] = perception
    frames, skipped = predict_frames(
        predictor,
        source,
        split,
        views,
        selection=cfg.actors,
        batch_size=batch_size,
        max_agents=max_agents,
        device=device,
        progress=progress,
    )
    if not frames[GT_HIST]:
        raise DataError(f"{source.name}/{split}: no scene frame with a full 6 s future to score")
    tags = sorted(set().union(*(f.tags for f in frames[GT_HIST])))
    results: dict[str | None, dict[str, Any]] = {}
    for name in [None, *tags]:
        chosen = {view: [f for f in fs if name is None or name in f.tags] for view, fs in frames.items()}
        part: dict[str, Any] = {}
        if "scene" in protocols:
            part["scene"] = joint_world_metrics(chosen[GT_HIST], cfg.worlds)
        if "occupancy" in protocols:
            part["occupancy"] = occupancy_metrics(chosen, cfg)
            part["occupancy"]["perception"] = described
        results[name] = part
    return {
        "num_frames": len(frames[GT_HIST]),
        "num_skipped_scenes": len(skipped),
        "protocols": results[None],
        "slices": {
            str(tag): {"num_frames": sum(tag in f.tags for f in frames[GT_HIST]), "protocols": results[tag]}
            for tag in tags
        },
    }


def joint_world_metrics(frames: Sequence[FramePrediction], worlds: WorldAssemblyConfig) -> dict[str, Any]:
    """The scene metrics of ``frames`` with matched and with independent worlds.

    Returns:
        ``{"matched": {metric: value}, "independent": {...}, "num_frames", "num_scored_actors"}``;
        metric names carry S (``avgMinADE6`` for S = 6). Frames without a scored actor are left out.
    """
    s = worlds.num_worlds
    matched: list[SceneCounts] = []
    independent: list[SceneCounts] = []
    for f in frames:
        gt, gt_valid, scored = _actor_truth(f)
        if not scored.any():
            continue
        trajs, probs = repeat_modes(f.trajs, f.probs, s)
        matched.append(scene_counts(assemble_worlds(trajs, probs, config=worlds).trajs, gt, scored, gt_valid))
        independent.append(scene_counts(independent_worlds(trajs, probs, s).trajs, gt, scored, gt_valid))
    out: dict[str, Any] = {"num_frames": len(matched), "num_scored_actors": sum(c.n_scored for c in matched)}
    if matched:
        out["matched"] = _named(aggregate_scene_counts(matched), s)
        out["independent"] = _named(aggregate_scene_counts(independent), s)
    return out


def occupancy_metrics(views: Mapping[str, Sequence[FramePrediction]], cfg: SceneEvalConfig) -> dict[str, Any]:
    """Occupancy IoU per view (``gt_hist``, ``perceived``) against the ground-truth occupancy.

    Returns:
        ``{view: {"IoU", "IoU_mean", "IoU_0.5s", ...}, "num_frames"}``.
    """
    occ = cfg.occupancy
    truth_cache: dict[tuple[str, int], np.ndarray] = {}
    out: dict[str, Any] = {}
    for view, frames in views.items():
        acc = OccupancyIoU(occ.horizon_names())
        for f in frames:
            key = (f.scene, f.time_index)
            if key not in truth_cache:
                truth_cache[key] = _truth_occupancy(f.truth, cfg)
            keep = np.isin(f.types, cfg.occupancy_types) & ~f.is_ego & (f.sizes > 0).all(axis=1)
            pred = predicted_occupancy(
                f.trajs[keep],
                f.probs[keep],
                f.sizes[keep, 0],
                f.sizes[keep, 1],
                f.xy[keep],
                f.heading[keep],
                occ,
            )
            acc.update(pred, truth_cache[key])
        if frames:
            out[view] = acc.compute()
    out["num_frames"] = len(views.get(GT_HIST, ()))
    return out


def _truth_occupancy(truth: FrameTruth, cfg: SceneEvalConfig) -> np.ndarray:
    keep = np.isin(truth.types, cfg.occupancy_types) & ~truth.is_ego & (truth.sizes > 0).all(axis=1)
    return gt_occupancy(
        truth.future[keep],
        truth.sizes[keep, 0],
        truth.sizes[keep, 1],
        truth.xy[keep],
        truth.heading[keep],
        gt_valid=truth.future_valid[keep],
        gt_heading=truth.future_heading[keep],
        config=cfg.occupancy,
    )


def _actor_truth(f: FramePrediction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per actor: ground-truth future (M, T, 2), its validity (M, T) and whether it is scored (M,)."""
    rows = f.truth_rows
    has = rows >= 0
    safe = np.where(has, rows, 0)
    gt = np.where(has[:, None, None], f.truth.future[safe], 0.0)
    valid = f.truth.future_valid[safe] & has[:, None]
    return gt, valid, np.asarray(valid.all(axis=1))


def _named(metrics: dict[str, float], s: int) -> dict[str, float]:
    rename = {"avgMinADE": f"avgMinADE{s}", "avgMinFDE": f"avgMinFDE{s}"}
    return {rename.get(k, k): v for k, v in metrics.items()}


def _identity(scene: Scene) -> Scene:
    return scene
