"""What every predictor returns, and the predictor interface shared by baselines and the model.

:class:`Prediction` is in each target's frame (what the model computes). :func:`in_world` adds the
same trajectories and goals in the dataset's world frame and the ego (BEV) frame, as a
:class:`WorldPrediction` (what ``bevtraj.load(...).predict`` returns; docs/predictions.md).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, TypeVar, runtime_checkable

import torch
from torch import nn

from bevtraj.conventions import MAX_AGENTS
from bevtraj.data.schema import Batch
from bevtraj.geometry import se2_apply

_T = TypeVar("_T")
_TensorFn = Callable[[torch.Tensor], torch.Tensor]


def _map_list(fn: _TensorFn, values: list[torch.Tensor]) -> list[torch.Tensor]:
    return [fn(v) for v in values]


def _map_opt(fn: _TensorFn, value: torch.Tensor | None) -> torch.Tensor | None:
    return None if value is None else fn(value)


@dataclass(frozen=True)
class SamplingLocations:
    """Deformable-attention sampling locations of BEVTraj, ego-frame metres (for plots).

    Attributes:
        encoder_bda: Per encoder-BDA layer (B, Nm, heads, points, 2) (empty without BEV / BDA).
        sgcp_bda: Per SGCP decoder-BDA layer (B, Nq, heads, points, 2) (empty without SGCP or BEV).
        itp: (B, K, heads, points, 2) ITP sampling locations, or None without BEV.
        itr: Per ITR layer (B, K, T', heads, points, 2), T' = T / steps_per_token (empty without BEV).
    """

    encoder_bda: list[torch.Tensor] = field(default_factory=list)
    sgcp_bda: list[torch.Tensor] = field(default_factory=list)
    itp: torch.Tensor | None = None
    itr: list[torch.Tensor] = field(default_factory=list)

    def map_tensors(self, fn: _TensorFn) -> SamplingLocations:
        """The same locations with ``fn`` applied to every tensor (e.g. a move to the CPU)."""
        return SamplingLocations(
            encoder_bda=_map_list(fn, self.encoder_bda),
            sgcp_bda=_map_list(fn, self.sgcp_bda),
            itp=_map_opt(fn, self.itp),
            itr=_map_list(fn, self.itr),
        )


@dataclass(frozen=True)
class PredictionAux:
    """Auxiliary outputs of a learned predictor: per-layer outputs (for the loss) and where the
    model looked (for plots). Every tensor is batch-first (B, ...); a field a model does not
    produce is None (an empty list for the per-layer lists of :class:`SamplingLocations`).

    Attributes:
        layer_trajs: Per decoder stage (BEVTraj: ITP, then each ITR layer; baselines: one)
            (B, K, T, 5) trajectories; the last is ``Prediction.trajs``.
        layer_logits: Per stage (B, K) mode logits.
        goal_fde: (B, K) predicted final displacement error of each SGCP goal, or None.
        goal_center: (B, 2) the learned center the goals are offsets from (target frame), or None.
        dense_future: (B, N, T, 4) target-frame x, y, vx, vy of every agent (the dense
            prediction head), or None.
        references: (B, K, 2) ITP reference points (goals or anchors), target frame, or None.
        sgcp_token_positions: (B, Nq, 2) SGCP decoder-BDA token positions, target frame, or None.
        encoder_bda_positions: (B, Nm, 2) encoder BDA token positions, target frame, or None.
        locations: Deformable sampling locations (ego metres), or None.
    """

    layer_trajs: list[torch.Tensor] | None = None
    layer_logits: list[torch.Tensor] | None = None
    goal_fde: torch.Tensor | None = None
    goal_center: torch.Tensor | None = None
    dense_future: torch.Tensor | None = None
    references: torch.Tensor | None = None
    sgcp_token_positions: torch.Tensor | None = None
    encoder_bda_positions: torch.Tensor | None = None
    locations: SamplingLocations | None = None

    def map_tensors(self, fn: _TensorFn) -> PredictionAux:
        """The same outputs with ``fn`` applied to every tensor (e.g. a move to the CPU, a slice)."""
        return PredictionAux(
            layer_trajs=None if self.layer_trajs is None else _map_list(fn, self.layer_trajs),
            layer_logits=None if self.layer_logits is None else _map_list(fn, self.layer_logits),
            goal_fde=_map_opt(fn, self.goal_fde),
            goal_center=_map_opt(fn, self.goal_center),
            dense_future=_map_opt(fn, self.dense_future),
            references=_map_opt(fn, self.references),
            sgcp_token_positions=_map_opt(fn, self.sgcp_token_positions),
            encoder_bda_positions=_map_opt(fn, self.encoder_bda_positions),
            locations=None if self.locations is None else self.locations.map_tensors(fn),
        )


def require_aux(value: _T | None, name: str) -> _T:
    """``value`` (the field ``name`` of a prediction's aux), or a ValueError naming it when None.

    Raises:
        ValueError: The prediction lacks the field (``aux`` None or the field None).
    """
    if value is None:
        raise ValueError(f"Prediction.aux lacks {name!r} (None), needed by the loss")
    return value


@dataclass
class Prediction:
    """Multimodal prediction for the B targets of a batch, in each target's frame.

    Attributes:
        trajs: (B, K, FUTURE_STEPS, 5) mu_x, mu_y, sigma_x, sigma_y, rho per step.
        probs: (B, K) mode probabilities, each row sums to 1.
        goals: (B, K, 2) goal candidates, or None for predictors without goals.
        aux: Per-layer outputs (for the loss) and deformable sampling locations (for plots), or
            None for predictors without them (see :class:`PredictionAux`).
    """

    trajs: torch.Tensor
    probs: torch.Tensor
    goals: torch.Tensor | None = None
    aux: PredictionAux | None = None

    @property
    def num_modes(self) -> int:
        return int(self.trajs.shape[1])


@runtime_checkable
class Predictor(Protocol):
    """Anything that maps a :class:`Batch` to a :class:`Prediction` (CV, CTRV, BEVTraj, ...)."""

    def predict(self, batch: Batch) -> Prediction: ...


def agent_slots(predictor: object, max_agents: int | None = None) -> int:
    """Agent slots N of the windows ``predictor`` is run on.

    ``max_agents`` when given; else the predictor's own ``max_agents`` (a checkpoint's
    ``data.max_agents``: the N it was trained with); else :data:`~bevtraj.conventions.MAX_AGENTS`.
    A model that attends to every agent it is given (the HD-map baseline) predicts differently from
    windows cut with more slots than it was trained on, so the evaluations default to its own N.
    """
    if max_agents is not None:
        return max_agents
    return int(getattr(predictor, "max_agents", MAX_AGENTS))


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
        The :class:`WorldPrediction` (tensors on the CPU; aux kept as it is).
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
        aux=pred.aux,
        trajs_world=se2_apply(world, means),
        goals_world=se2_apply(world, goals),
        trajs_ego=se2_apply(ego, means),
        target_world=world,
        target_to_ego=ego,
        sample_ids=list(batch.sample_ids),
        target_ids=list(batch.target_ids),
    )


def concat_predictions(parts: Sequence[WorldPrediction]) -> WorldPrediction:
    """Join the predictions of consecutive batches along B (their aux too, tensor by tensor).

    Args:
        parts: At least one prediction, each with the same K, T and aux layout.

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
        aux=_concat_aux([p.aux for p in parts]),
        trajs_world=cat("trajs_world"),
        goals_world=cat("goals_world"),
        trajs_ego=cat("trajs_ego"),
        target_world=cat("target_world"),
        target_to_ego=cat("target_to_ego"),
        sample_ids=[i for p in parts for i in p.sample_ids],
        target_ids=[i for p in parts for i in p.target_ids],
    )


def _concat_aux(values: Sequence[PredictionAux | None]) -> PredictionAux | None:
    """Concatenate each field's batch-first tensors (detached, on the CPU) along B; a field (or
    the whole aux) missing in the first part is missing in the result."""
    if values[0] is None:
        return None
    parts = _present(values, "aux")
    locations = (
        _present([p.locations for p in parts], "locations") if parts[0].locations is not None else None
    )
    return PredictionAux(
        layer_trajs=_cat_list([p.layer_trajs for p in parts], "layer_trajs"),
        layer_logits=_cat_list([p.layer_logits for p in parts], "layer_logits"),
        goal_fde=_cat([p.goal_fde for p in parts], "goal_fde"),
        dense_future=_cat([p.dense_future for p in parts], "dense_future"),
        references=_cat([p.references for p in parts], "references"),
        sgcp_token_positions=_cat([p.sgcp_token_positions for p in parts], "sgcp_token_positions"),
        encoder_bda_positions=_cat([p.encoder_bda_positions for p in parts], "encoder_bda_positions"),
        locations=None
        if locations is None
        else SamplingLocations(
            encoder_bda=_cat_layers([v.encoder_bda for v in locations]),
            sgcp_bda=_cat_layers([v.sgcp_bda for v in locations]),
            itp=_cat([v.itp for v in locations], "locations.itp"),
            itr=_cat_layers([v.itr for v in locations]),
        ),
    )


def _present(values: Sequence[_T | None], name: str) -> list[_T]:
    """``values``, checked to be all set (the parts of one prediction have the same aux layout)."""
    out = [v for v in values if v is not None]
    if len(out) != len(values):
        raise ValueError(f"concat_predictions: {name} is set in some parts but not in others")
    return out


def _cat(values: Sequence[torch.Tensor | None], name: str) -> torch.Tensor | None:
    if values[0] is None:
        return None
    return torch.cat([v.detach().cpu() for v in _present(values, name)])


def _cat_layers(values: Sequence[list[torch.Tensor]]) -> list[torch.Tensor]:
    """Per-layer tensors, each layer concatenated along B (the first part sets the layers)."""
    return [torch.cat([v[i].detach().cpu() for v in values]) for i in range(len(values[0]))]


def _cat_list(values: Sequence[list[torch.Tensor] | None], name: str) -> list[torch.Tensor] | None:
    return None if values[0] is None else _cat_layers(_present(values, name))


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
