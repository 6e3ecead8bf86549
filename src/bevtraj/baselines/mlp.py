"""A plain MLP forecaster: the sanity row of every table (``bevtraj train mlp``, ``--model mlp``).

What a practitioner tries first: a 3-layer MLP (512 wide) over the target's 21-step history and the
current states of the next few agent slots (nearest first), predicting K modes as per-step
velocities integrated over time, trained winner-takes-all exactly like BEVTraj's ``wta`` recipe
(the same :func:`bevtraj.model.losses.wta_terms`: SmoothL1 on the best mode's means, the Gaussian
NLL of its sigmas, cross-entropy of the mode logits). No map, no BEV, no attention.

Inputs per step (target frame, units of :data:`bevtraj.model.scaling.MOTION_SCALE_M`): x, y, vx,
vy, sin and cos of the heading, validity; padded or invalid entries are zeros.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from bevtraj.baselines.velocity_modes import WTALossConfig, velocity_prediction, wta_loss
from bevtraj.conventions import FUTURE_STEPS, PAST_STEPS, AgentFeature
from bevtraj.data.schema import Batch
from bevtraj.model.scaling import MOTION_SCALE_M
from bevtraj.nn.mlp import MLP
from bevtraj.nn.top_mode import check_top_mode, with_top_mode
from bevtraj.prediction import Prediction, predict_in_eval

_COLUMNS = (AgentFeature.X, AgentFeature.Y, AgentFeature.VX, AgentFeature.VY,
            AgentFeature.SIN_HEADING, AgentFeature.COS_HEADING)  # fmt: skip
_SCALE = (MOTION_SCALE_M, MOTION_SCALE_M, MOTION_SCALE_M, MOTION_SCALE_M, 1.0, 1.0)
_STEP_FEATURES = len(_COLUMNS) + 1


@dataclass
class MLPConfig(WTALossConfig):
    """The MLP baseline.

    The number of modes is the experiment's ``model.num_modes`` (one value for every model of a
    table, so the MLP row has BEVTraj's K).

    Attributes:
        hidden_dim: Width of the hidden layers.
        num_layers: Linear layers (>= 2).
        neighbours: Agent slots after the target whose current state is an input.

    The loss fields (``sigma_min``, ``reg_weight``, ...) are :class:`WTALossConfig`'s.
    """

    hidden_dim: int = 512
    num_layers: int = 3
    neighbours: int = 8

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        checks = (
            ("hidden_dim", self.hidden_dim >= 1),
            ("num_layers", self.num_layers >= 2),
            ("neighbours", self.neighbours >= 0),
            *self.loss_checks(),
        )
        for name, ok in checks:
            if not ok:
                raise ValueError(f"MLPConfig.{name} is out of range, got {getattr(self, name)}")


def mlp_inputs(batch: Batch, neighbours: int) -> torch.Tensor:
    """(B, PAST_STEPS * 7 + neighbours * 7) flat input: the target's history, then neighbour states.

    Neighbour slots beyond the batch's N, padded slots and invalid steps are zeros.
    """
    scale = batch.agents_past.new_tensor(_SCALE)
    cols = list(_COLUMNS)

    def rows(states: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        v = valid[..., None].to(states.dtype)
        return torch.cat((states[..., cols] / scale * v, v), dim=-1)

    history = rows(batch.agents_past[:, 0], batch.agents_past_valid[:, 0]).flatten(1)
    b, n = batch.agent_mask.shape
    now = rows(batch.agents_past[:, 1:, -1], batch.agents_past_valid[:, 1:, -1] & batch.agent_mask[:, 1:])
    take = min(neighbours, n - 1)
    others = now.new_zeros(b, neighbours, _STEP_FEATURES)
    others[:, :take] = now[:, :take]
    return torch.cat((history, others.flatten(1)), dim=1)


class MLPBaseline(nn.Module):
    """The MLP forecaster with BEVTraj's model interface (``forward``, ``loss``, ``predict``).

    Args:
        cfg: Its configuration.
        num_modes: Modes K.
        top_mode: Which mode carries the highest probability in eval mode (:mod:`bevtraj.nn.top_mode`).
    """

    def __init__(self, cfg: MLPConfig, num_modes: int, top_mode: str = "probability") -> None:
        super().__init__()
        cfg.validate()
        self.top_mode = check_top_mode(top_mode)
        if num_modes < 1:
            raise ValueError(f"MLPBaseline: num_modes must be >= 1, got {num_modes}")
        self.cfg = cfg
        self.num_modes = k = num_modes
        in_dim = PAST_STEPS * _STEP_FEATURES + cfg.neighbours * _STEP_FEATURES
        self.net = MLP(in_dim, cfg.hidden_dim, k * (FUTURE_STEPS * 5 + 1), cfg.num_layers, nn.ReLU)

    def forward(self, batch: Batch) -> Prediction:
        """trajs (B, K, T, 5), probs (B, K); aux ``layer_trajs`` / ``layer_logits`` (one layer)."""
        b, k = batch.batch_size, self.num_modes
        out = self.net(mlp_inputs(batch, self.cfg.neighbours).to(next(self.parameters()).dtype))
        logits = out[:, :k]
        raw = out[:, k:].view(b, k, FUTURE_STEPS, 5)
        pred = velocity_prediction(raw, logits, self.cfg.sigma_min)
        return pred if self.training else with_top_mode(pred, self.top_mode)

    def loss(self, pred: Prediction, batch: Batch) -> dict[str, torch.Tensor]:
        """``reg``, ``sigma``, ``cls`` (weighted) and ``total`` (:func:`wta_loss`)."""
        return wta_loss(pred, batch, self.cfg)

    def predict(self, batch: Batch) -> Prediction:
        """Inference in eval mode without gradients."""
        return predict_in_eval(self, batch)


__all__ = ["MLPBaseline", "MLPConfig", "mlp_inputs"]
