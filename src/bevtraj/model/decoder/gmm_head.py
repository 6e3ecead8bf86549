"""Per-step bivariate-Gaussian trajectory head and per-mode score head."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from bevtraj.nn.mlp import MLP


class GMMHead(nn.Module):
    """Maps per-token mode embeddings to (mu_x, mu_y, sigma_x, sigma_y, rho) per step and a logit per mode.

    ``sigma = softplus(raw) + sigma_min`` and ``rho = rho_max · tanh(raw)`` keep the covariance valid.
    Each of the T / ``steps_per_token`` tokens of a mode predicts ``steps_per_token`` consecutive steps.

    Args:
        d_model: Embedding size D.
        num_steps: Future steps T.
        cls_step_dim: Per-step width of the score head before flattening over T.
        sigma_min: Floor of sigma (metres).
        rho_max: Bound of |rho| (< 1).
        scale_m: Metres per unit of the raw mean output.
        cumulative: The raw per-step means are displacements, summed over the T steps.
        steps_per_token: Steps predicted by each token (divides T; 1 = one token per step).
    """

    def __init__(
        self,
        d_model: int,
        num_steps: int,
        cls_step_dim: int = 32,
        sigma_min: float = 0.01,
        rho_max: float = 0.9,
        scale_m: float = 1.0,
        cumulative: bool = False,
        steps_per_token: int = 1,
    ) -> None:
        super().__init__()
        if steps_per_token < 1 or num_steps % steps_per_token:
            raise ValueError(f"GMMHead: steps_per_token {steps_per_token} must divide num_steps {num_steps}")
        self.steps_per_token = steps_per_token
        if not 0.0 < rho_max < 1.0:
            raise ValueError(f"GMMHead: rho_max must be in (0, 1), got {rho_max}")
        if sigma_min <= 0.0:
            raise ValueError(f"GMMHead: sigma_min must be > 0, got {sigma_min}")
        self.sigma_min = sigma_min
        self.rho_max = rho_max
        self.scale_m = scale_m
        self.cumulative = cumulative
        self.reg = MLP(d_model, d_model, 5 * steps_per_token, num_layers=3, activation=nn.ReLU)
        self.cls_step = nn.Sequential(nn.Linear(d_model, cls_step_dim), nn.ReLU())
        # No bias on the logit: the softmax over modes is shift-invariant, so it would never train.
        self.cls = nn.Sequential(
            nn.Linear(num_steps // steps_per_token * cls_step_dim, d_model),
            nn.ReLU(),
            nn.Linear(d_model, 1, bias=False),
        )

    def forward(self, x: torch.Tensor, base: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Predict the GMM components.

        Args:
            x: (B, K, T', D) per-token mode embeddings, T' = T / steps_per_token.
            base: (B, K, T, 2) trajectory the predicted means are added to (a refined or anchor
                path), or None for absolute means.

        Returns:
            ``(traj (B, K, T, 5), logits (B, K))``, target frame metres.
        """
        b, k, tokens, _ = x.shape
        raw = self.reg(x).view(b, k, tokens * self.steps_per_token, 5)
        delta = raw[..., :2] * self.scale_m
        if self.cumulative:
            delta = delta.cumsum(dim=-2)
        mu = delta if base is None else base + delta
        sigma = F.softplus(raw[..., 2:4]) + self.sigma_min
        rho = self.rho_max * torch.tanh(raw[..., 4:5])
        traj = torch.cat((mu, sigma, rho), dim=-1)
        logits = self.cls(self.cls_step(x).flatten(-2)).squeeze(-1)
        return traj, logits
