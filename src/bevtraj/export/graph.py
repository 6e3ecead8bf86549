"""What an exported BEVTraj graph takes and returns: plain tensors in, trajectories out.

The model's ``forward`` takes a :class:`~bevtraj.data.schema.Batch`; :class:`ExportGraph` takes the
few tensors the model actually reads (the target's and its neighbours' past, their masks, the
target-to-ego pose and the BEV input of the chosen kind) and builds that batch inside the traced
function. Input kinds (:data:`INPUT_KINDS`):

* ``none``: a model without BEV (the trajectory-only variant);
* ``bev``: a precomputed BEV map ``bev`` (B, C_bev, H, W), which bypasses the sensor encoder (for a
  ``precomputed`` or ``labels`` checkpoint, or a sensor checkpoint whose encoder runs elsewhere);
* ``lidar``: a LiDAR sweep ``lidar`` (B, P, 5) with ``lidar_mask`` (B, P), through the LiDAR-only
  sensor encoder (``sensor.mode lidar``).

Every graph returns ``trajs`` (B, K, T, 5), ``probs`` (B, K) and ``goals`` (B, K, 2) in the target
frame (the modes' end points for models without goals).
"""

from __future__ import annotations

import torch
from torch import nn

from bevtraj.conventions import FUTURE_STEPS
from bevtraj.data.schema import Batch

INPUT_KINDS: tuple[str, ...] = ("none", "bev", "lidar")
AGENT_INPUTS: tuple[str, ...] = ("agents_past", "agents_past_valid", "agent_mask", "target_to_ego")
"""Inputs of every kind: (B, N, t, F) float32, (B, N, t) bool, (B, N) bool, (B, 3) float32."""
KIND_INPUTS: dict[str, tuple[str, ...]] = {"none": (), "bev": ("bev",), "lidar": ("lidar", "lidar_mask")}
OUTPUTS: tuple[str, ...] = ("trajs", "probs", "goals")


def input_names(kind: str) -> tuple[str, ...]:
    """The graph's input names, in order, for an input kind of :data:`INPUT_KINDS`."""
    return AGENT_INPUTS + KIND_INPUTS[kind]


class ExportGraph(nn.Module):
    """The model as a function of tensors (see the module docstring).

    Args:
        model: A model with ``forward(batch, bev=None) -> Prediction`` (BEVTraj) or
            ``forward(batch)`` (kinds ``none`` / ``lidar``).
        kind: One of :data:`INPUT_KINDS`.
    """

    def __init__(self, model: nn.Module, kind: str) -> None:
        super().__init__()
        if kind not in INPUT_KINDS:
            raise ValueError(f"unknown input kind {kind!r}; expected one of {INPUT_KINDS}")
        self.model = model
        self.kind = kind

    def forward(
        self,
        agents_past: torch.Tensor,
        agents_past_valid: torch.Tensor,
        agent_mask: torch.Tensor,
        target_to_ego: torch.Tensor,
        *bev_input: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, N, t, F), (B, N, t), (B, N), (B, 3) [+ bev | lidar, lidar_mask] -> trajs, probs, goals."""
        b, n = agents_past.shape[0], agents_past.shape[1]
        future = torch.zeros(b, n, FUTURE_STEPS, 4, dtype=agents_past.dtype)
        batch = Batch(
            agents_past=agents_past,
            agents_past_valid=agents_past_valid,
            agents_future=future,
            agents_future_valid=torch.zeros(b, n, FUTURE_STEPS, dtype=torch.bool),
            agent_mask=agent_mask,
            agent_types=torch.zeros(b, n, dtype=torch.int64),
            ego_slot=torch.zeros(b, dtype=torch.int64),
            future_keyframe=torch.zeros(b, FUTURE_STEPS, dtype=torch.bool),
            target_to_ego=target_to_ego,
            target_world=torch.zeros(b, 3, dtype=torch.float64),
        )
        if self.kind == "bev":
            pred = self.model(batch, bev=bev_input[0])
        else:
            if self.kind == "lidar":
                batch.lidar, batch.lidar_mask = bev_input
            pred = self.model(batch)
        goals = pred.trajs[:, :, -1, :2] if pred.goals is None else pred.goals
        return pred.trajs, pred.probs, goals
