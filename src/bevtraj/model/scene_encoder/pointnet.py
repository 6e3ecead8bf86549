"""PointNet-like polyline encoder (MTR-style): per-step MLP, masked max-pool over time, concat the
pooled feature back to every step, MLP, masked max-pool again, output MLP."""

from __future__ import annotations

import torch
from torch import nn

from bevtraj.nn.mlp import MLP


def masked_max(x: torch.Tensor, valid: torch.Tensor, dim: int) -> torch.Tensor:
    """Max of ``x`` over ``dim`` ignoring entries where ``valid`` is False (0 where none is valid).

    Args:
        x: (..., L, D) with ``dim`` pointing at L.
        valid: Same shape as ``x`` without the last axis.
        dim: Axis to reduce (of ``x``; negative axes count from the end of ``x``).
    """
    mask = valid.unsqueeze(-1)
    filled = x.masked_fill(~mask, float("-inf"))
    out = filled.max(dim=dim).values
    anyv = mask.any(dim=dim)
    return torch.where(anyv, out, torch.zeros_like(out))


class PointNetEncoder(nn.Module):
    """Compress (B, N, t, D) step features into (B, N, D) agent features.

    Args:
        d_model: Feature size D.
        num_layers: Linear layers after the concat (>= 1).
    """

    def __init__(self, d_model: int, num_layers: int = 3) -> None:
        super().__init__()
        self.pre = nn.Sequential(nn.Linear(d_model, d_model), nn.LayerNorm(d_model), nn.ReLU())
        layers: list[nn.Module] = []
        in_dim = 2 * d_model
        for _ in range(max(1, num_layers - 1)):
            layers += [nn.Linear(in_dim, d_model), nn.LayerNorm(d_model), nn.ReLU()]
            in_dim = d_model
        self.mid = nn.Sequential(*layers)
        self.out = MLP(d_model, d_model, d_model, activation=nn.ReLU)

    def forward(self, x: torch.Tensor, step_valid: torch.Tensor) -> torch.Tensor:
        """Encode.

        Args:
            x: (B, N, t, D) per-step features.
            step_valid: (B, N, t) bool.

        Returns:
            (B, N, D); zero for agents without a valid step.
        """
        h = self.pre(x)
        pooled = masked_max(h, step_valid, dim=-2)  # (B, N, D)
        h = torch.cat((h, pooled.unsqueeze(-2).expand_as(h)), dim=-1)
        h = masked_max(self.mid(h), step_valid, dim=-2)
        agent_valid = step_valid.any(-1, keepdim=True)
        out = self.out(h)
        return torch.where(agent_valid, out, torch.zeros_like(out))
