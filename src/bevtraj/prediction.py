"""What every predictor returns, and the predictor interface shared by baselines and the model.

:class:`Prediction` is in each target's frame (what the model computes). :func:`in_world` adds the
same trajectories and goals in the dataset's world frame and the ego (BEV) frame, as a
:class:`WorldPrediction` (what ``bevtraj.load(...).predict`` returns; docs/predictions.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, cast, runtime_checkable

import torch
from torch import nn

from bevtraj.data.schema import Batch
from bevtraj.geometry import se2_apply


@dataclass
class Prediction:
    """Multimodal prediction for the B targets of a batch, in each target's frame.

    Attributes:
        trajs: (B, K, FUTURE_STEPS, 5) mu_x, mu_y, sigma_x, sigma_y, rho per step.
        probs: (B, K) mode probabilities, each row sums to 1.
        goals: (B, K, 2) goal candidates, or None for predictors without goals.
        extras: Per-layer outputs (for the loss) and deformable sampling locations (for plots).
    """

    trajs: torch.Tensor
    probs: torch.Tensor
    goals: torch.Tensor | None = None
    extras: dict[str, object] = field(default_factory=dict)

    @property
    def num_modes(self) -> int:
        return int(self.trajs.shape[1])


@runtime_checkable
class Predictor(Protocol):
    """Anything that maps a :class:`Batch` to a :class:`Prediction` (CV, CTRV, BEVTraj, ...)."""

    def predict(self, batch: Batch) -> Prediction: ...


@dataclass(kw_only=True)
class WorldPrediction(Prediction):
    """A :class:`Prediction` with its trajectories and goals also in the world and ego frames.

    Attributes (besides those of :class:`Prediction`, all in the target frame):
        trajs_world: (B, K, T, 2) float64 predicted means in the dataset's world frame (metres).
        goals_world: (B, K, 2) float64 goals in the world frame (the modes' end points for
            predictors without goals).
        trajs_ego: (B, K, T, 2) float64 predicted means in the ego (BEV) frame at "now" (from the
            batch's float32 ``target_to_ego``: about 1e-5 m of rounding 100 m from the ego).
        target_world: (B, 3) float64 pose (x, y, yaw) of each target frame in the world frame.
        target_to_ego: (B, 3) float64 pose of each target frame in the ego frame.
        sample_ids: B ids ``<scene>/<time_index>/<target_id>``.
        target_ids: B target agent ids.
    """

    trajs_world: torch.Tensor
    goals_world: torch.Tensor
    trajs_ego: torch.Tensor
    target_world: torch.Tensor
    target_to_ego: torch.Tensor
    sample_ids: list[str]
    target_ids: list[str]

    @property
    def goals_target(self) -> torch.Tensor:
        """(B, K, 2) goals in the target frame (the modes' end points when there are no goals)."""
        return self.trajs[:, :, -1, :2] if self.goals is None else self.goals


def in_world(pred: Prediction, batch: Batch) -> WorldPrediction:
    """Put a target-frame prediction of ``batch`` into the world and ego frames.

    ``world = R(yaw) @ target + (x, y)`` with ``(x, y, yaw) = batch.target_world``, computed in
    float64; the ego frame uses ``batch.target_to_ego`` the same way.

    Args:
        pred: Prediction of the batch's B targets (trajs (B, K, T, 5), probs (B, K), goals (B, K, 2)).
        batch: The batch it was made from.

    Returns:
        The :class:`WorldPrediction` (tensors on the CPU; extras kept as they are).
    """
    trajs = pred.trajs.detach().cpu()
    means = trajs[..., :2].double()
    goals = means[:, :, -1] if pred.goals is None else pred.goals.detach().cpu().double()
    world = batch.target_world.detach().cpu().double()
    ego = batch.target_to_ego.detach().cpu().double()
    return WorldPrediction(
        trajs=trajs,
        probs=pred.probs.detach().cpu(),
        goals=None if pred.goals is None else pred.goals.detach().cpu(),
        extras=pred.extras,
        trajs_world=se2_apply(world, means),
        goals_world=se2_apply(world, goals),
        trajs_ego=se2_apply(ego, means),
        target_world=world,
        target_to_ego=ego,
        sample_ids=list(batch.sample_ids),
        target_ids=list(batch.target_ids),
    )


def concat_predictions(parts: Sequence[WorldPrediction]) -> WorldPrediction:
    """Join the predictions of consecutive batches along B (extras too: tensors, lists, dicts).

    Args:
        parts: At least one prediction, each with the same K, T and extras layout.

    Returns:
        One :class:`WorldPrediction` of all their targets, in order.
    """
    if not parts:
        raise ValueError("concat_predictions needs at least one prediction")
    if len(parts) == 1:
        return parts[0]

    def cat(name: str) -> torch.Tensor:
        return torch.cat([getattr(p, name) for p in parts])

    goals = None if parts[0].goals is None else torch.cat([p.goals for p in parts if p.goals is not None])
    return WorldPrediction(
        trajs=cat("trajs"),
        probs=cat("probs"),
        goals=goals,
        extras=cast(dict[str, object], _concat_extras([p.extras for p in parts])),
        trajs_world=cat("trajs_world"),
        goals_world=cat("goals_world"),
        trajs_ego=cat("trajs_ego"),
        target_world=cat("target_world"),
        target_to_ego=cat("target_to_ego"),
        sample_ids=[i for p in parts for i in p.sample_ids],
        target_ids=[i for p in parts for i in p.target_ids],
    )


def _concat_extras(values: Sequence[object]) -> object:
    """Concatenate batch-first tensors, element-wise lists and key-wise dicts; keep anything else."""
    first = values[0]
    if isinstance(first, torch.Tensor):
        return torch.cat([cast(torch.Tensor, v).detach().cpu() for v in values])
    if isinstance(first, dict):
        return {k: _concat_extras([v[k] for v in values]) for k in first}  # type: ignore[index]
    if isinstance(first, list | tuple):
        return [_concat_extras([v[i] for v in values]) for i in range(len(first))]  # type: ignore[index]
    return first


@torch.no_grad()
def predict_in_eval(model: nn.Module, batch: Batch) -> Prediction:
    """``model(batch)`` in eval mode without gradients; the previous train / eval mode is restored."""
    was_training = model.training
    model.eval()
    try:
        out = model(batch)
        assert isinstance(out, Prediction)
        return out
    finally:
        model.train(was_training)
