"""Initial Trajectory Prediction (paper Sec. III-B-2).

Content queries Q_c cross-attend to the scene context C (agent key-padding mask applied), then
deformably attend into the decoder BEV around the (detached) goals moved to the ego frame; the sine
PE of the goals is the positional query. A temporal bottleneck expands D -> T' x d_b -> D per token,
giving (B, K, T', D) with T' = T / ``decoder.steps_per_token`` (paper: T' = T, one token per step),
and the GMM head predicts the initial trajectories (every step) and mode logits.

With ``decoder.anchor="goal"`` the means are a residual on the constant-acceleration path from the
target's velocity to each mode's goal (so mode k reaches for goal k); with ``decoder.cumulative``
the per-step outputs are velocities (units of 10 m/s with ``normalize``) integrated over time.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from bevtraj.conventions import DT
from bevtraj.geometry import se2_apply
from bevtraj.model.config import ModelConfig
from bevtraj.model.decoder.anchor import constant_acceleration_path
from bevtraj.model.decoder.gmm_head import GMMHead
from bevtraj.model.scaling import output_scale
from bevtraj.nn.global_attention import bev_attention
from bevtraj.nn.mlp import MLP
from bevtraj.nn.positional import sine_embedding


@dataclass
class StageOutput:
    """Output of one decoder stage (ITP or one ITR layer).

    Attributes:
        embedding: (B, K, T', D) per-token mode embeddings (T' = T / steps_per_token).
        traj: (B, K, T, 5) mu_x, mu_y, sigma_x, sigma_y, rho (target frame).
        logits: (B, K) mode logits.
        locations: Deformable sampling locations in ego metres: (B, K, heads, points, 2) for ITP,
            (B, K, T', heads, points, 2) for ITR; None without BEV.
    """

    embedding: torch.Tensor
    traj: torch.Tensor
    logits: torch.Tensor
    locations: torch.Tensor | None


class InitialTrajectoryPrediction(nn.Module):
    """ITP.

    Args:
        cfg: Resolved :class:`ModelConfig`.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d, dec = cfg.d_model, cfg.decoder
        self.use_bev = cfg.use_bev
        self.range_m = cfg.bev_range_m
        self.pe_temperature = dec.pe_temperature
        self.future_steps = cfg.future_steps
        self.tokens = cfg.future_steps // dec.steps_per_token
        self.bottleneck_dim = dec.bottleneck_dim
        self.pos_mlp = MLP(d, d, d)
        self.ctx_attn = nn.MultiheadAttention(d, dec.num_heads, dropout=dec.dropout, batch_first=True)
        self.norm1, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d)
        if cfg.use_bev:
            self.deform = bev_attention(
                dec.bev_attention,
                d,
                dec.num_heads,
                dec.num_points,
                grid=cfg.grid,
                positional_keys=cfg.positional_keys,
                dropout=dec.dropout,
                pe_temperature=dec.deform_pe_temperature,
                value_dim=cfg.bev_value_channels,
            )
            self.norm2 = nn.LayerNorm(d)
        self.ffn = MLP(d, dec.ffn_dim, d, dropout=dec.dropout)
        self.drop = nn.Dropout(dec.dropout)
        self.expand = nn.Sequential(nn.Linear(d, self.tokens * dec.bottleneck_dim), nn.GELU())
        self.lift = nn.Sequential(nn.Linear(dec.bottleneck_dim, d), nn.GELU())
        self.anchored = dec.anchor == "goal"
        scale = output_scale(cfg.normalize) * (DT if dec.cumulative else 1.0)
        self.head = GMMHead(
            d,
            cfg.future_steps,
            dec.cls_step_dim,
            dec.sigma_min,
            dec.rho_max,
            scale,
            dec.cumulative,
            dec.steps_per_token,
        )

    def forward(
        self,
        query: torch.Tensor,
        goals: torch.Tensor,
        context: torch.Tensor,
        context_mask: torch.Tensor,
        bev: torch.Tensor | None,
        target_to_ego: torch.Tensor,
        velocity: torch.Tensor | None = None,
        bev_index: torch.Tensor | None = None,
    ) -> StageOutput:
        """Initial trajectories from the content queries and goals.

        Args:
            query: (B, K, D) content queries Q_c.
            goals: (B, K, 2) reference goals, target frame metres (detached by the caller).
            context: (B, N, D) scene context C.
            context_mask: (B, N) bool, True = valid agent.
            bev: (B, D, H, W) decoder BEV value map, or None.
            target_to_ego: (B, 3) poses.
            velocity: (B, 2) target-frame velocity at "now" (needed with ``anchor="goal"``).
            bev_index: (B,) int64 map of each window with ``bev`` (M, D, H, W), one per sensor frame.

        Returns:
            :class:`StageOutput` with embedding (B, K, T', D).
        """
        b, k, _ = query.shape
        pos = self.pos_mlp(sine_embedding(goals, query.shape[-1], self.pe_temperature, self.range_m))
        att = self.ctx_attn(query + pos, context, context, key_padding_mask=~context_mask, need_weights=False)
        x = self.norm1(query + self.drop(att[0]))
        locations = None
        if self.use_bev:
            if bev is None:
                raise ValueError("ITP: bev is required when use_bev is True")
            ref = se2_apply(target_to_ego, goals)
            out = self.deform(x, ref, bev, query_pos=pos, value_index=bev_index)
            x = self.norm2(x + self.drop(out.output))
            locations = out.locations
        x = self.norm3(x + self.drop(self.ffn(x)))
        steps = self.expand(x).view(b, k, self.tokens, self.bottleneck_dim)
        emb = self.lift(steps)  # (B, K, T', D)
        base = None
        if self.anchored:
            if velocity is None:
                raise ValueError("ITP: velocity is required with decoder.anchor='goal'")
            base = constant_acceleration_path(goals, velocity, self.future_steps, DT)
        traj, logits = self.head(emb, base=base)
        return StageOutput(emb, traj, logits, locations)
