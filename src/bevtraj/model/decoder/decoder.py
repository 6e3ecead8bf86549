"""Iterative Deformable Decoder: SGCP -> ITP -> L x ITR (paper Sec. III-B).

Reference points are detached between stages: the goals before ITP, each stage's means before the
next ITR layer. A sinusoidal time encoding is added to the ITP embedding before the ITR layers.

SGCP off (ablation): the mode queries are K learnable seeds plus a projection of the encoded target
history (no FiLM, no BDA, no goals); ITP's references / positional queries are K learnable anchor
points in the target frame (not detached: they are parameters and learn through the positional
queries and the deformable sampling).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from bevtraj.conventions import DT
from bevtraj.model.config import ModelConfig
from bevtraj.model.decoder.anchor import LearnedCenter, current_velocity, offset_origin
from bevtraj.model.decoder.itp import InitialTrajectoryPrediction, StageOutput
from bevtraj.model.decoder.itr import RefinementLayer
from bevtraj.model.decoder.sgcp import HistoryEmbedding, SGCPOutput, SparseGoalProposal
from bevtraj.model.scaling import output_scale
from bevtraj.nn.positional import time_encoding


@dataclass
class DecoderOutput:
    """Everything the decoder produced.

    Attributes:
        trajs: Per stage (ITP, then each ITR layer) (B, K, T, 5).
        logits: Per stage (B, K).
        goals: (B, K, 2) SGCP goals (target frame), or None with SGCP off.
        goal_fde: (B, K) predicted FDE of each goal, or None with SGCP off.
        references: (B, K, 2) the ITP reference points (goals or anchors), target frame.
        center: (B, 2) the learned center of the goals or anchors (``goal_center="learned"``), or None.
        sgcp: The SGCP output (BDA token positions / sampling locations), or None.
        itp_locations: (B, K, heads, points, 2) ego metres, or None without BEV.
        itr_locations: Per ITR layer (B, K, T', heads, points, 2) ego metres (empty without BEV;
            T' = T / steps_per_token).
    """

    trajs: list[torch.Tensor]
    logits: list[torch.Tensor]
    goals: torch.Tensor | None
    goal_fde: torch.Tensor | None
    references: torch.Tensor
    center: torch.Tensor | None = None
    sgcp: SGCPOutput | None = None
    itp_locations: torch.Tensor | None = None
    itr_locations: list[torch.Tensor] = field(default_factory=list)


class IterativeDeformableDecoder(nn.Module):
    """The decoder.

    Args:
        cfg: Resolved :class:`ModelConfig`.
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        d, k = cfg.d_model, cfg.num_modes
        self.use_sgcp = cfg.sgcp
        self.anchored = cfg.decoder.anchor == "goal"
        self.future_steps = cfg.future_steps
        if cfg.sgcp:
            self.sgcp = SparseGoalProposal(cfg)
        else:
            self.history = HistoryEmbedding(cfg)
            self.seeds = nn.Parameter(torch.empty(k, d))
            nn.init.xavier_uniform_(self.seeds)
            self.query_proj = nn.Linear(d, d)
            self.anchors = nn.Parameter(torch.empty(k, 2).uniform_(-1.0, 1.0) * cfg.decoder.anchor_init_m)
            self.center = (
                LearnedCenter(d, output_scale(cfg.normalize), cfg.future_steps, DT)
                if cfg.decoder.goal_center == "learned"
                else None
            )
        self.itp = InitialTrajectoryPrediction(cfg)
        self.time_pe: torch.Tensor
        tokens = cfg.future_steps // cfg.decoder.steps_per_token
        self.register_buffer("time_pe", time_encoding(tokens, d), persistent=False)
        self.itr = nn.ModuleList(RefinementLayer(cfg) for _ in range(cfg.decoder.num_refine_layers))

    def forward(
        self,
        target_past: torch.Tensor,
        target_valid: torch.Tensor,
        target_to_ego: torch.Tensor,
        context: torch.Tensor,
        context_mask: torch.Tensor,
        bev: torch.Tensor | None,
        bev_index: torch.Tensor | None = None,
    ) -> DecoderOutput:
        """Decode K trajectories.

        Args:
            target_past: (B, t, F) the target's rows of ``agents_past``.
            target_valid: (B, t) bool.
            target_to_ego: (B, 3) target-to-ego poses.
            context: (B, N, D) scene context C.
            context_mask: (B, N) bool, True = valid agent.
            bev: (B, D, H, W) decoder BEV value map, or None (trajectory-only).
            bev_index: (B,) int64 map of each window with ``bev`` (M, D, H, W), one per sensor
                frame: windows of one frame read one map (no per-window copy), or None.

        Returns:
            :class:`DecoderOutput`.
        """
        b = target_past.shape[0]
        velocity = current_velocity(target_past)
        sgcp_out: SGCPOutput | None = None
        goals = goal_fde = center = None
        if self.use_sgcp:
            sgcp_out = self.sgcp(
                target_past, target_valid, target_to_ego, context, context_mask, bev, bev_index
            )
            query, goals, goal_fde, center = sgcp_out.query, sgcp_out.goals, sgcp_out.fde, sgcp_out.center
            references = goals.detach()
        else:
            h, _ = self.history(target_past, target_valid, target_to_ego)
            query = self.seeds.unsqueeze(0) + self.query_proj(h)[:, None]
            references = self.anchors.unsqueeze(0).expand(b, -1, -1)
            origin, center = offset_origin(
                self.center, self.anchored, h, context[:, 0], velocity, self.future_steps, DT
            )
            if origin is not None:  # anchors as offsets from the center or the constant-velocity end point
                references = references + origin

        stage: StageOutput = self.itp(
            query, references, context, context_mask, bev, target_to_ego, velocity, bev_index
        )
        trajs, logits = [stage.traj], [stage.logits]
        itp_locations = stage.locations
        itr_locations: list[torch.Tensor] = []
        x = stage.embedding + self.time_pe.to(stage.embedding.dtype)
        for layer in self.itr:
            stage = layer(
                x, stage.traj[..., :2].detach(), context, context_mask, bev, target_to_ego, bev_index
            )
            x = stage.embedding
            trajs.append(stage.traj)
            logits.append(stage.logits)
            if stage.locations is not None:
                itr_locations.append(stage.locations)
        return DecoderOutput(
            trajs, logits, goals, goal_fde, references, center, sgcp_out, itp_locations, itr_locations
        )
