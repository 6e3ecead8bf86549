"""Dense future prediction for every agent (MTR-style): regress each agent's future from its scene
feature, re-encode the predicted future and fuse it back into the feature."""

from __future__ import annotations

import torch
from torch import nn

from bevtraj.nn.mlp import MLP


class DenseFuture(nn.Module):
    """Predict (T, 4) x, y, vx, vy per agent and fuse the prediction into its feature.

    Args:
        d_model: Feature size D.
        future_steps: Horizon T.
        dropout: Dropout in the MLPs.
        scale_m: Metres per unit of the position input and of the predicted x, y, vx, vy (1: raw).
    """

    def __init__(self, d_model: int, future_steps: int, dropout: float = 0.0, scale_m: float = 1.0) -> None:
        super().__init__()
        self.future_steps = future_steps
        self.scale_m = scale_m
        self.pos_mlp = MLP(2, d_model, d_model, num_layers=3)
        self.head = MLP(2 * d_model, d_model, future_steps * 4, num_layers=3, dropout=dropout)
        self.future_mlp = MLP(future_steps * 4, d_model, d_model, num_layers=3, dropout=dropout)
        self.fuse = MLP(2 * d_model, d_model, d_model, num_layers=2, dropout=dropout)

    def forward(
        self, feat: torch.Tensor, position: torch.Tensor, valid: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Predict and fuse.

        Args:
            feat: (B, N, D) agent features.
            position: (B, N, 2) current (last valid) positions, target frame.
            valid: (B, N) bool.

        Returns:
            fused features (B, N, D) and dense future (B, N, T, 4) = x, y (current position plus the
            predicted offset), vx, vy in the target frame; both zero where ``valid`` is False.
        """
        b, n, _ = feat.shape
        pos_in = self.pos_mlp(position / self.scale_m)
        raw = self.head(torch.cat((feat, pos_in), -1)).view(b, n, self.future_steps, 4)
        # The re-encoding sees offsets (translation-free); the output is absolute.
        fused = self.fuse(torch.cat((feat, self.future_mlp(raw.flatten(-2))), -1))
        raw = raw * self.scale_m
        future = torch.cat((raw[..., :2] + position[:, :, None, :], raw[..., 2:]), -1)
        keep = valid[..., None]
        fused = torch.where(keep, fused, torch.zeros_like(fused))
        future = torch.where(keep[..., None], future, torch.zeros_like(future))
        return fused, future
