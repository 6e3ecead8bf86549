"""Iterative Trajectory Refinement layer (paper Sec. III-B-3).

Per layer, on the (B, K, T, D) embedding with the previous layer's means (detached) as positions:
temporal self-attention over T, mode self-attention over K, cross-attention to the scene context C
(agent key-padding mask), per-step deformable attention into the decoder BEV referenced at the
current trajectory (ego frame), FFN; then residual (dx, dy) on the previous means plus fresh
sigma / rho and mode logits. Post-norm residual blocks throughout. With ``decoder.steps_per_token``
s > 1 each token stands for s consecutive steps and is placed (positional query, deformable
reference) at the previous mean of its last step.
"""

from __future__ import annotations

import torch
from torch import nn

from bevtraj.geometry import se2_apply
from bevtraj.model.config import ModelConfig
from bevtraj.model.decoder.gmm_head import GMMHead
from bevtraj.model.decoder.itp import StageOutput
from bevtraj.nn.global_attention import bev_attention
from bevtraj.nn.mlp import MLP
from bevtraj.nn.positional import sine_embedding


class RefinementLayer(nn.Module):
    """One ITR layer.

    Args:
        cfg: Resolved :class:`ModelConfig`.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d, dec = cfg.d_model, cfg.decoder
        self.use_bev = cfg.use_bev
        self.range_m = cfg.bev_range_m
        self.pe_temperature = dec.pe_temperature
        self.pos_mlp = MLP(d, d, d)
        self.temporal = nn.MultiheadAttention(d, dec.num_heads, dropout=dec.dropout, batch_first=True)
        self.modes = nn.MultiheadAttention(d, dec.num_heads, dropout=dec.dropout, batch_first=True)
        self.ctx_attn = nn.MultiheadAttention(d, dec.num_heads, dropout=dec.dropout, batch_first=True)
        self.norm_t, self.norm_m, self.norm_c, self.norm_f = (nn.LayerNorm(d) for _ in range(4))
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
            self.norm_d = nn.LayerNorm(d)
        self.ffn = MLP(d, dec.ffn_dim, d, dropout=dec.dropout)
        self.drop = nn.Dropout(dec.dropout)
        self.steps_per_token = dec.steps_per_token
        self.head = GMMHead(
            d,
            cfg.future_steps,
            dec.cls_step_dim,
            dec.sigma_min,
            dec.rho_max,
            steps_per_token=dec.steps_per_token,
        )

    def forward(
        self,
        x: torch.Tensor,
        mu_prev: torch.Tensor,
        context: torch.Tensor,
        context_mask: torch.Tensor,
        bev: torch.Tensor | None,
        target_to_ego: torch.Tensor,
        bev_index: torch.Tensor | None = None,
    ) -> StageOutput:
        """Refine.

        Args:
            x: (B, K, T', D) embedding of the previous stage (T' = T / steps_per_token).
            mu_prev: (B, K, T, 2) previous means, target frame (detached by the caller).
            context: (B, N, D) scene context C.
            context_mask: (B, N) bool, True = valid agent.
            bev: (B, D, H, W) decoder BEV value map, or None.
            target_to_ego: (B, 3) poses.
            bev_index: (B,) int64 map of each window with ``bev`` (M, D, H, W), one per sensor frame.

        Returns:
            :class:`StageOutput`; locations (B, K, T', heads, points, 2).
        """
        b, k, t, d = x.shape
        s = self.steps_per_token
        token_xy = mu_prev[:, :, s - 1 :: s]  # (B, K, T', 2): each token's last step
        pos = self.pos_mlp(sine_embedding(token_xy, d, self.pe_temperature, self.range_m))

        # Temporal self-attention: the T steps of each mode are the tokens.
        xt, pt = x.reshape(b * k, t, d), pos.reshape(b * k, t, d)
        att = self.temporal(xt + pt, xt + pt, xt, need_weights=False)[0]
        x = self.norm_t(xt + self.drop(att)).view(b, k, t, d)

        # Mode self-attention: the K modes at each step are the tokens.
        xm = x.transpose(1, 2).reshape(b * t, k, d)
        pm = pos.transpose(1, 2).reshape(b * t, k, d)
        att = self.modes(xm + pm, xm + pm, xm, need_weights=False)[0]
        x = self.norm_m(xm + self.drop(att)).view(b, t, k, d).transpose(1, 2)

        # Cross-attention to C: all K x T queries of a sample share its agents.
        xc, pc = x.reshape(b, k * t, d), pos.reshape(b, k * t, d)
        att = self.ctx_attn(xc + pc, context, context, key_padding_mask=~context_mask, need_weights=False)[0]
        xc = self.norm_c(xc + self.drop(att))

        locations = None
        if self.use_bev:
            if bev is None:
                raise ValueError("ITR: bev is required when use_bev is True")
            ref = se2_apply(target_to_ego, token_xy.reshape(b, k * t, 2))
            out = self.deform(xc, ref, bev, query_pos=pc, value_index=bev_index)
            xc = self.norm_d(xc + self.drop(out.output))
            locations = out.locations.view(b, k, t, *out.locations.shape[2:])
        xc = self.norm_f(xc + self.drop(self.ffn(xc)))
        emb = xc.view(b, k, t, d)
        traj, logits = self.head(emb, base=mu_prev)
        return StageOutput(emb, traj, logits, locations)
