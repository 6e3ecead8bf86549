"""Sparse Goal Candidate Proposal (paper Sec. III-B-1).

K learnable mode seeds P (K x D) are modulated by FiLM from the encoded target history s; a
decoder-side BDA aggregates the BEV around reference points predicted from that history; the mode
queries cross-attend to the BDA tokens (keys carry the sine PE of each token's position moved into
the target frame), then self-attend across modes; MLP heads give K goals (target frame, metres) and
K predicted FDEs. Recipe switches (off in the paper): ``decoder.sgcp_context`` adds the scene context
C to the keys beside the BDA tokens; ``decoder.goal_offset="speed"`` makes part of each goal's offset
relative to the constant-velocity distance.

Reference points: the chosen history encoding (``sgcp_reference``: target frame, ego frame or both)
predicts per-token offsets that are added to learnable per-token base points; the result is in the
target frame (normalised relative geometry) and is moved into the ego frame for the BDA.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from bevtraj.conventions import DT, AgentFeature
from bevtraj.geometry import se2_apply, se2_apply_inverse, se2_rotate
from bevtraj.model.config import ModelConfig
from bevtraj.model.decoder.anchor import (
    GOAL_OFFSET_DIMS,
    LearnedCenter,
    current_velocity,
    offset_origin,
    speed_scaled_offsets,
)
from bevtraj.model.scaling import MOTION_SCALE_M, output_scale
from bevtraj.model.scene_encoder.bda import BEVDeformableAggregation
from bevtraj.nn.mlp import MLP
from bevtraj.nn.positional import sine_embedding

_GEOMETRIC = (AgentFeature.X, AgentFeature.Y, AgentFeature.SIN_HEADING, AgentFeature.COS_HEADING,
              AgentFeature.VX, AgentFeature.VY)  # fmt: skip
_INVARIANT = (AgentFeature.LENGTH, AgentFeature.WIDTH, AgentFeature.HEIGHT, AgentFeature.TYPE_VEHICLE,
              AgentFeature.TYPE_PEDESTRIAN, AgentFeature.TYPE_CYCLIST, AgentFeature.TYPE_OTHER,
              AgentFeature.IS_TARGET, AgentFeature.IS_EGO, AgentFeature.TIME_OFFSET)  # fmt: skip
HISTORY_FEATURES = len(_GEOMETRIC) + len(_INVARIANT) + 1
"""Per-step features of one frame's history encoding (geometry, frame-invariant columns, validity)."""


def target_state_features(
    target_past: torch.Tensor, target_valid: torch.Tensor, target_to_ego: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The target dynamic state s in the target frame and in the ego frame.

    Args:
        target_past: (B, t, F) the target's rows of ``agents_past`` (``AgentFeature`` columns).
        target_valid: (B, t) bool.
        target_to_ego: (B, 3) pose of the target frame in the ego frame.

    Returns:
        ``(target_frame, ego_frame)``, each (B, t, HISTORY_FEATURES): x, y, sin, cos of heading, vx, vy
        (positions and velocities / 10), then the frame-invariant columns, then validity. Invalid
        steps are zero (validity 0).
    """
    xy = target_past[..., [AgentFeature.X, AgentFeature.Y]]
    sc = target_past[..., [AgentFeature.SIN_HEADING, AgentFeature.COS_HEADING]]
    vel = target_past[..., [AgentFeature.VX, AgentFeature.VY]]
    inv = target_past[..., list(_INVARIANT)]
    valid = target_valid[..., None]

    xy_e = se2_apply(target_to_ego, xy)
    vel_e = se2_rotate(target_to_ego, vel)
    # Rotating the heading's unit vector (cos, sin) by theta gives the ego-frame heading.
    cs_e = se2_rotate(target_to_ego, sc.flip(-1))
    sc_e = cs_e.flip(-1)

    def pack(p: torch.Tensor, h: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        feats = torch.cat((p / MOTION_SCALE_M, h, v / MOTION_SCALE_M, inv, valid.to(p.dtype)), dim=-1)
        return torch.where(valid, feats, torch.zeros_like(feats))

    return pack(xy, sc, vel), pack(xy_e, sc_e, vel_e)


class TargetHistoryEncoder(nn.Module):
    """Per-step MLP, flattened over the t steps, then an MLP to D: (B, t, F) -> (B, D)."""

    def __init__(self, past_steps: int, step_dim: int, d_model: int) -> None:
        super().__init__()
        self.step = MLP(HISTORY_FEATURES, step_dim, step_dim)
        self.out = MLP(past_steps * step_dim, d_model, d_model)

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        return self.out(self.step(feats).flatten(-2))


class HistoryEmbedding(nn.Module):
    """Encodes the target history in both frames.

    Returns ``(h, h_ref)``: h (B, D) from both frames (FiLM, queries) and h_ref (B, D) the encoding
    selected by ``sgcp_reference`` for the reference points.
    """

    def __init__(self, cfg: ModelConfig, reference: str = "both") -> None:
        super().__init__()
        d = cfg.d_model
        self.reference = reference
        self.target_enc = TargetHistoryEncoder(cfg.past_steps, cfg.decoder.history_step_dim, d)
        self.ego_enc = TargetHistoryEncoder(cfg.past_steps, cfg.decoder.history_step_dim, d)
        self.fuse = MLP(2 * d, d, d)

    def forward(
        self, target_past: torch.Tensor, target_valid: torch.Tensor, target_to_ego: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        tc, ec = target_state_features(target_past, target_valid, target_to_ego)
        h_tc, h_ec = self.target_enc(tc), self.ego_enc(ec)
        h = self.fuse(torch.cat((h_tc, h_ec), dim=-1))
        h_ref = {"target": h_tc, "ego": h_ec, "both": h}[self.reference]
        return h, h_ref


class FiLM(nn.Module):
    """Query-specific affine modulation ``q' = (1 + gamma) * q + beta``, (gamma, beta) = MLP([q ‖ h]).

    The last layer is zero-initialised, so the modulation starts as the identity.
    """

    def __init__(self, d_model: int) -> None:
        super().__init__()
        self.mlp = MLP(2 * d_model, d_model, 2 * d_model)
        nn.init.zeros_(self.mlp.last.weight)
        nn.init.zeros_(self.mlp.last.bias)

    def forward(self, query: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """query (B, K, D), cond (B, D) -> (B, K, D)."""
        gamma, beta = self.mlp(torch.cat((query, cond[:, None].expand_as(query)), dim=-1)).chunk(2, dim=-1)
        return (1.0 + gamma) * query + beta


class SGCPBlock(nn.Module):
    """Cross-attention of the mode queries to keys (+ positional keys), mode self-attention, FFN."""

    def __init__(self, d_model: int, num_heads: int, ffn_dim: int, dropout: float) -> None:
        super().__init__()
        self.cross = nn.MultiheadAttention(d_model, num_heads, dropout=dropout, batch_first=True)
        self.modes = nn.MultiheadAttention(d_model, num_heads, dropout=dropout, batch_first=True)
        self.ffn = MLP(d_model, ffn_dim, d_model, dropout=dropout)
        self.norm1, self.norm2, self.norm3 = (
            nn.LayerNorm(d_model),
            nn.LayerNorm(d_model),
            nn.LayerNorm(d_model),
        )
        self.drop = nn.Dropout(dropout)

    def forward(
        self, q: torch.Tensor, keys: torch.Tensor, values: torch.Tensor, key_padding: torch.Tensor | None
    ) -> torch.Tensor:
        """q (B, K, D); keys / values (B, M, D); key_padding (B, M) True = ignore, or None."""
        att = self.cross(q, keys, values, key_padding_mask=key_padding, need_weights=False)[0]
        q = self.norm1(q + self.drop(att))
        q = self.norm2(q + self.drop(self.modes(q, q, q, need_weights=False)[0]))
        return self.norm3(q + self.drop(self.ffn(q)))


@dataclass
class SGCPOutput:
    """Result of :class:`SparseGoalProposal`.

    Attributes:
        query: (B, K, D) content queries Q_c.
        goals: (B, K, 2) goal candidates, target frame metres.
        fde: (B, K) predicted final displacement error of each goal.
        center: (B, 2) the learned center the goals are offsets from (``goal_center="learned"``),
            else None.
        token_positions: (B, Nq, 2) decoder-BDA token positions in the target frame (None without BEV).
        references_ego: (B, Nq, 2) reference points given to the decoder BDA (None without BEV).
        locations: Per decoder-BDA layer (B, Nq, heads, points, 2) ego-frame sampling locations.
    """

    query: torch.Tensor
    goals: torch.Tensor
    fde: torch.Tensor
    center: torch.Tensor | None = None
    token_positions: torch.Tensor | None = None
    references_ego: torch.Tensor | None = None
    locations: list[torch.Tensor] = field(default_factory=list)


class SparseGoalProposal(nn.Module):
    """SGCP: FiLM-conditioned mode seeds, decoder-side BDA, token cross-attention, goal + FDE heads.

    Args:
        cfg: Resolved :class:`ModelConfig` (``cfg.use_bev`` False: the queries attend to the scene
            context C instead of BDA tokens).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d, k, dec = cfg.d_model, cfg.num_modes, cfg.decoder
        self.use_bev = cfg.use_bev
        self.range_m = cfg.bev_range_m
        self.pe_temperature = dec.pe_temperature
        self.seeds = nn.Parameter(torch.empty(k, d))
        nn.init.xavier_uniform_(self.seeds)
        self.history = HistoryEmbedding(cfg, cfg.sgcp_reference)
        self.film = FiLM(d)
        if cfg.use_bev:
            nq = dec.sgcp_bda.num_queries
            self.bda = BEVDeformableAggregation(dec.sgcp_bda)
            self.bda_query = nn.Linear(d, d)
            self.ref_offsets = MLP(d, d, 2 * nq)
            # Learnable base points in the target frame, biased ahead of the target.
            r = cfg.bev_range_m
            base = torch.rand(nq, 2) * torch.tensor([r, r]) + torch.tensor([-0.25 * r, -0.5 * r])
            self.ref_base = nn.Parameter(base)
            self.key_pos = MLP(d, d, d)
        self.blocks = nn.ModuleList(
            SGCPBlock(d, dec.num_heads, dec.ffn_dim, dec.dropout) for _ in range(dec.sgcp_layers)
        )
        self.goal_offset = dec.goal_offset
        self.with_context = dec.sgcp_context
        self.goal_head = MLP(d, d, GOAL_OFFSET_DIMS[dec.goal_offset], num_layers=2, activation=nn.ReLU)
        self.goal_scale = output_scale(cfg.normalize)
        self.anchored = dec.anchor == "goal"
        self.future_steps = cfg.future_steps
        self.center = None
        if dec.goal_center == "learned":  # reads the history encoding and the target's scene feature
            self.center = LearnedCenter(d, self.goal_scale, cfg.future_steps, DT)
        self.fde_head = MLP(d, d, 1, num_layers=2, activation=nn.ReLU)

    def forward(
        self,
        target_past: torch.Tensor,
        target_valid: torch.Tensor,
        target_to_ego: torch.Tensor,
        context: torch.Tensor,
        context_mask: torch.Tensor,
        bev: torch.Tensor | None,
        bev_index: torch.Tensor | None = None,
    ) -> SGCPOutput:
        """Propose K goals.

        Args:
            target_past: (B, t, F) target rows of ``agents_past``.
            target_valid: (B, t) bool.
            target_to_ego: (B, 3) target-to-ego poses.
            context: (B, N, D) scene context C (used without BEV, or with ``sgcp_context``).
            context_mask: (B, N) bool, True = valid agent.
            bev: (B, D, H, W) decoder BEV value map, or None (trajectory-only).
            bev_index: (B,) int64 map of each window with ``bev`` (M, D, H, W), one per sensor frame.

        Returns:
            :class:`SGCPOutput`.
        """
        b = target_past.shape[0]
        h, h_ref = self.history(target_past, target_valid, target_to_ego)
        q = self.film(self.seeds.unsqueeze(0).expand(b, -1, -1), h)

        positions: torch.Tensor | None = None
        refs_ego: torch.Tensor | None = None
        locations: list[torch.Tensor] = []
        if self.use_bev:
            if bev is None:
                raise ValueError("SGCP: bev is required when use_bev is True")
            refs_tgt = self.ref_base + self.ref_offsets(h_ref).view(b, -1, 2)
            refs_ego = se2_apply(target_to_ego, refs_tgt)
            query_init = self.bda.query_embed.unsqueeze(0) + self.bda_query(h)[:, None]
            out = self.bda(bev, reference_init=refs_ego, query_init=query_init, value_index=bev_index)
            positions = se2_apply_inverse(target_to_ego, out.positions_ego)
            pe = sine_embedding(positions, q.shape[-1], self.pe_temperature, self.range_m)
            keys, values, padding = out.tokens + self.key_pos(pe), out.tokens, None
            locations = out.locations
            if self.with_context:  # the agents too: BDA tokens first, then the scene context
                no_pad = torch.zeros(out.tokens.shape[:2], dtype=torch.bool, device=out.tokens.device)
                keys = torch.cat((keys, context), dim=1)
                values = torch.cat((values, context), dim=1)
                padding = torch.cat((no_pad, ~context_mask), dim=1)
        else:
            keys, values, padding = context, context, ~context_mask
        for block in self.blocks:
            q = block(q, keys, values, padding)
        velocity = current_velocity(target_past)
        raw = self.goal_head(q)
        if self.goal_offset == "speed":
            goals = speed_scaled_offsets(raw, velocity, self.future_steps, DT, self.goal_scale)
        else:
            goals = raw * self.goal_scale
        origin, center = offset_origin(
            self.center, self.anchored, h, context[:, 0], velocity, self.future_steps, DT
        )
        if origin is not None:  # goals as offsets from the center or the constant-velocity end point
            goals = goals + origin
        fde = self.fde_head(q).squeeze(-1)
        return SGCPOutput(q, goals, fde, center, positions, refs_ego, locations)
