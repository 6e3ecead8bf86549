"""Pre-Encoder (paper Sec. III-A): per-step agent embedding, then 2 x [temporal self-attention with a
sinusoidal time encoding, social self-attention across agents per step] (AutoBots-style).

Masked everywhere: invalid steps are never keys, padded agents never influence valid ones, and rows
with no valid key at all attend to (zeroed) padding only so nothing turns NaN; every invalid token's
output is set to zero.
"""

from __future__ import annotations

import torch
from torch import nn

from bevtraj.model.scaling import agent_feature_scale
from bevtraj.model.scene_encoder.config import EncoderConfig
from bevtraj.nn.positional import time_encoding


def _attend(layer: nn.Module, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Masked self-attention over axis 1 of ``x`` (S, L, D) with ``valid`` (S, L); invalid rows -> 0."""
    ignore = ~valid
    ignore = ignore & valid.any(-1, keepdim=True)  # fully-invalid rows: attend to all (zeros), no NaN
    out = layer(x, src_key_padding_mask=ignore)
    return torch.where(valid[..., None], out, torch.zeros_like(out))


class PreEncoder(nn.Module):
    """Embed agent histories and mix them in time and across agents.

    Args:
        cfg: :class:`EncoderConfig` (d_model, num_agent_features, past_steps, pre_encoder_*).
    """

    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.use_attention = cfg.use_pre_encoder
        self.embed = nn.Linear(cfg.num_agent_features, d)
        scale = agent_feature_scale(cfg.num_agent_features) if cfg.normalize else None
        self.input_scale: torch.Tensor | None
        self.register_buffer("input_scale", scale, persistent=False)
        self.register_buffer("time_pe", time_encoding(cfg.past_steps, d), persistent=False)
        self.time_pe: torch.Tensor
        num = cfg.pre_encoder_layers if cfg.use_pre_encoder else 0

        def block() -> nn.TransformerEncoderLayer:
            return nn.TransformerEncoderLayer(
                d, cfg.pre_encoder_heads, cfg.pre_encoder_ffn_dim, cfg.dropout, batch_first=True
            )

        self.temporal = nn.ModuleList(block() for _ in range(num))
        self.social = nn.ModuleList(block() for _ in range(num))

    def forward(self, agents_past: torch.Tensor, step_valid: torch.Tensor) -> torch.Tensor:
        """Encode histories.

        Args:
            agents_past: (B, N, t, F) agent features (``AgentFeature`` columns).
            step_valid: (B, N, t) bool, True where the step is valid (and the agent is real).

        Returns:
            (B, N, t, D) per-step features, zero at invalid steps.
        """
        b, n, t, _ = agents_past.shape
        feats = agents_past * step_valid[..., None].to(agents_past.dtype)  # padded values never matter
        if self.input_scale is not None:
            feats = feats * self.input_scale.to(feats.dtype)
        x = self.embed(feats)
        x = torch.where(step_valid[..., None], x, torch.zeros_like(x))
        for temporal, social in zip(self.temporal, self.social, strict=True):
            y = (x + self.time_pe[:t]).reshape(b * n, t, -1)
            x = _attend(temporal, y, step_valid.reshape(b * n, t)).reshape(b, n, t, -1)
            y = x.transpose(1, 2).reshape(b * t, n, -1)
            valid_t = step_valid.transpose(1, 2).reshape(b * t, n)
            x = _attend(social, y, valid_t).reshape(b, t, n, -1).transpose(1, 2)
        return x
