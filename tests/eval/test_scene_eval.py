"""The scene-level protocols end to end on hand-built scenes with answers computed independently."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bevtraj.baselines import ConstantVelocity
from bevtraj.conventions import FUTURE_STEPS, AgentFeature, AgentType
from bevtraj.data.schema import Batch, DataError, Scene
from bevtraj.eval.scene_eval import evaluate_scenes
from bevtraj.prediction import Prediction

from .test_evaluate import MemorySource

T = 100
TAU = np.arange(1, FUTURE_STEPS + 1) * 0.1


class SceneSource(MemorySource):
    """MemorySource (vehicle windows at keyframes) that holds every agent and a BEV extent."""

    all_agents = True
    bev_extent_m = 51.2


def make_scene(name: str, tracks: list[tuple[np.ndarray, int, tuple[float, float]]], **kw: object) -> Scene:
    """Scene from (positions (T, 2) with NaN = invalid, type, (length, width)); the ego is the last."""
    pos = np.stack([p for p, _, _ in tracks])
    valid = ~np.isnan(pos).any(axis=-1)
    heading = np.zeros(valid.shape)
    moving = np.diff(np.nan_to_num(pos), axis=1)
    heading[:, 1:] = np.where(
        np.linalg.norm(moving, axis=-1) > 0, np.arctan2(moving[..., 1], moving[..., 0]), 0
    )
    heading[:, 0] = heading[:, 1]
    n = len(tracks)
    return Scene(
        name=name,
        source="memory",
        timestamps=np.arange(T) * 0.1,
        agent_ids=(*(f"a{i}" for i in range(n - 1)), "ego"),
        agent_types=np.array([k for _, k, _ in tracks], dtype=np.int64),
        sizes=np.array([[length, width, 1.5] for _, _, (length, width) in tracks]),
        positions=np.nan_to_num(pos),
        headings=heading,
        valid=valid,
        ego_index=n - 1,
        keyframe=np.arange(T) % 10 == 0,
        **kw,  # type: ignore[arg-type]
    )


def line(start: tuple[float, float], velocity: tuple[float, float], accel: float = 0.0) -> np.ndarray:
    t = np.arange(T)[:, None] * 0.1
    v = np.array(velocity)
    direction = v / max(np.linalg.norm(v), 1e-9)
    return np.array(start) + v * t + 0.5 * accel * direction * t**2


CAR = (4.0, 1.8)
V = int(AgentType.VEHICLE)


def lanes_scene(name: str = "lanes", **kw: object) -> Scene:
    """Three vehicles on parallel lanes 4 m apart (one accelerating), a pedestrian, the ego."""
    return make_scene(
        name,
        [
            (line((10, 4), (8, 0)), V, CAR),
            (line((0, 8), (6, 0), accel=1.0), V, CAR),
            (line((-10, -4), (10, 0)), V, CAR),
            (line((5, 12), (1, 0)), int(AgentType.PEDESTRIAN), (0.6, 0.6)),
            (line((0, 0), (9, 0)), V, (4.5, 1.9)),
        ],
        **kw,
    )


def cv_world_prediction(scene: Scene, row: int, t: int) -> np.ndarray:
    """Constant velocity from the backward difference at "now", in the world frame (T, 2)."""
    v = (scene.positions[row, t] - scene.positions[row, t - 1]) / 0.1 if t > 0 else np.zeros(2)
    return scene.positions[row, t] + v * TAU[:, None]


def test_scene_protocol_with_cv_matches_a_bruteforce_computation() -> None:
    scene = lanes_scene(tags=frozenset({"rain"}))
    source = SceneSource([scene, lanes_scene("dry")])
    result = evaluate_scenes(ConstantVelocity(), source, "all", progress=False)
    frames = list(range(0, T - FUTURE_STEPS, 10))  # keyframe windows with a full 6 s future
    assert result["num_frames"] == 2 * len(frames)
    fdes, ades, missed, scored = [], [], 0, 0
    for t in frames:
        rows = [r for r in range(5) if scene.valid[r, t]]  # every type is an actor, the ego too
        frame_fde, frame_ade = [], []
        for r in rows:
            err = np.linalg.norm(
                cv_world_prediction(scene, r, t) - scene.positions[r, t + 1 : t + 61], axis=1
            )
            frame_fde.append(err[-1])
            frame_ade.append(err.mean())
            missed += err[-1] > 2.0
            scored += 1
        fdes.append(np.mean(frame_fde))
        ades.append(np.mean(frame_ade))
    scene_part = result["protocols"]["scene"]
    assert scene_part["num_scored_actors"] == 2 * scored
    for worlds in ("matched", "independent"):  # one mode: every world is the CV prediction
        m = scene_part[worlds]
        assert m["avgMinFDE6"] == pytest.approx(np.mean(fdes), rel=1e-6)
        assert m["avgMinADE6"] == pytest.approx(np.mean(ades), rel=1e-6)
        assert m["ActorMR"] == pytest.approx(missed / scored)
        assert m["ActorCR"] == 0.0 and m["NodeCR"] == 0.0  # lanes 4 m apart: no actor within 1.6 m
    rain = result["slices"]["rain"]
    assert rain["num_frames"] == len(frames)
    assert rain["protocols"]["scene"]["matched"]["avgMinFDE6"] == pytest.approx(np.mean(fdes), rel=1e-6)


class GoOrStop:
    """Two modes in the target frame: keep the current velocity (p = 0.9) or stand still (0.1)."""

    uses_sensors = False

    def predict(self, batch: Batch) -> Prediction:
        v = batch.agents_past[:, 0, -1, [AgentFeature.VX, AgentFeature.VY]].double()
        go = v[:, None, :] * torch.from_numpy(TAU)[:, None]
        means = torch.stack((go, torch.zeros_like(go)), dim=1)  # (B, 2, T, 2)
        trajs = torch.cat((means, torch.ones_like(means), torch.zeros_like(means[..., :1])), dim=-1)
        return Prediction(trajs.float(), torch.tensor([[0.9, 0.1]]).repeat(batch.batch_size, 1))


def test_matching_removes_the_collisions_of_the_independent_worlds() -> None:
    # a0 drives +x, a1 drives +y; both reach the crossing point (40, 0) at t = 4 s from "now" = 0;
    # the ego stands 20 m from both paths.
    scene = make_scene(
        "cross",
        [
            (line((0, 0), (10, 0)), V, CAR),
            (line((40, -40), (0, 10)), V, CAR),
            (line((20, -20), (0, 0)), V, CAR),
        ],
    )
    source = SceneSource([scene])
    m = evaluate_scenes(GoOrStop(), source, "all", progress=False)["protocols"]["scene"]
    # Independent worlds 0-2 put both "go" modes together: both actors collide in those three worlds.
    assert m["independent"]["ActorCR_allworlds"] > 0.1 and m["independent"]["NodeCR_allworlds"] > 0
    assert m["matched"]["ActorCR_allworlds"] == 0.0 and m["matched"]["NodeCR_allworlds"] == 0.0
    # Frames 1 s, 2 s, 3 s: a0 and a1 collide in 3 of the 6 independent worlds (the ego never):
    # 2 actors x 3 worlds x 3 frames of 3 scored actors x 6 worlds x 4 frames.
    assert m["independent"]["ActorCR_allworlds"] == pytest.approx(18 / 72)


def static_scene() -> Scene:
    """Static vehicles at cell corners, a late vehicle (visible from step 5 on), a pedestrian, the ego."""
    late = line((0, 30), (0, 0))
    late[:5] = np.nan
    return make_scene(
        "static",
        [
            (line((10, 10), (0, 0)), V, CAR),
            (line((-20, 5), (0, 0)), V, CAR),
            (line((30, -15), (0, 0)), V, CAR),
            (late, V, CAR),
            (line((3, -3), (0, 0)), int(AgentType.PEDESTRIAN), (0.6, 0.6)),
            (line((0, 0), (0, 0)), V, (4.5, 1.9)),
        ],
    )


def test_occupancy_iou_gt_hist_and_perceived_against_cell_counts(tmp_path: Path) -> None:
    scene = static_scene()
    # Tracker output: the three visible vehicles exactly, plus a static false 4.5 x 1.9 m box.
    rows = ["scene,step,track_id,type,x,y,heading,length,width"]
    for row in range(3):
        x, y = scene.positions[row, 0]
        rows += [f"static,{t},trk{row},vehicle,{x},{y},0,4.0,1.8" for t in range(T)]
    rows += [f"static,{t},fp,vehicle,20,-20,0,4.5,1.9" for t in range(T)]
    tracks = tmp_path / "tracks.csv"
    tracks.write_text("\n".join(rows) + "\n")
    source = SceneSource([scene], keyframes_only=True)
    frames = evaluate_scenes(ConstantVelocity(), source, "all", ("occupancy",), tracks=tracks, progress=False)
    occ = frames["protocols"]["occupancy"]
    # Cells of 0.5 m whose centres lie in a box centred on a cell corner: 4.0 x 1.8 m -> 8 x 4,
    # 4.5 x 1.9 m -> 10 x 4; four horizons; frames t = 0, 1, 2, 3 s. The late car is in the truth
    # of every frame, but visible (and predicted) only from t = 1 s on; the tracker never sees it.
    # The pedestrian (not an occupancy type) and the ego are drawn nowhere.
    car, false = 8 * 4 * 4, 10 * 4 * 4
    assert occ["num_frames"] == 4
    assert occ["gt_hist"]["IoU"] == pytest.approx((3 + 3 * 4) * car / (4 * 4 * car))
    assert occ["gt_hist"]["IoU_2.0s"] == pytest.approx(15 / 16)
    assert occ["perceived"]["IoU"] == pytest.approx(4 * 3 * car / (4 * (4 * car + false)))
    assert "tracker output" in occ["perception"]


class NeverCalled:
    uses_sensors = False

    def predict(self, batch: Batch) -> Prediction:
        raise AssertionError("the protocol should have been refused before any prediction")


def test_protocols_a_source_cannot_serve_are_refused_before_any_work(tmp_path: Path) -> None:
    partial = MemorySource([lanes_scene()])  # the base class claims neither capability
    with pytest.raises(DataError, match=r"cannot serve --protocol scene: its scenes hold only the"):
        evaluate_scenes(NeverCalled(), partial, "all", ("scene",), progress=False)
    no_bev = SceneSource([lanes_scene()])
    no_bev.bev_extent_m = None  # type: ignore[assignment]
    with pytest.raises(DataError, match=r"no BEV extent \(trajectory-only\).*100 x 100 m"):
        evaluate_scenes(NeverCalled(), no_bev, "all", ("scene", "occupancy"), progress=False)
    small = SceneSource([lanes_scene()])
    small.bev_extent_m = 30.0  # type: ignore[assignment]
    with pytest.raises(DataError, match=r"a BEV extent of \+-30 m"):
        evaluate_scenes(NeverCalled(), small, "all", ("occupancy",), progress=False)
    with pytest.raises(DataError, match=r"tracker output .* not found"):
        missing = tmp_path / "none.csv"
        evaluate_scenes(NeverCalled(), SceneSource([lanes_scene()]), "all", ("occupancy",), tracks=missing)
    with pytest.raises(DataError, match="unknown scene protocol"):
        evaluate_scenes(NeverCalled(), SceneSource([lanes_scene()]), "all", ("paper",), progress=False)
