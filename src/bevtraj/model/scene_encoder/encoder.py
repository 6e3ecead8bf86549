"""Scene Context Encoder (paper Sec. III-A): Pre-Encoder + PointNet -> agent features A; BDA tokens
moved into the target frame; local self-attention over [agents ‖ BDA tokens]; dense future
prediction for every agent -> scene context C.

Frames: agent positions are target-frame metres; BDA positions come out of the BDA in ego-frame
metres and are moved into the target frame with the exact inverse of ``target_to_ego``
(``se2_apply_inverse``; the authors' release used a wrong inverse here).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from bevtraj.conventions import AgentFeature
from bevtraj.data.schema import Batch
from bevtraj.geometry import BEVGrid, se2_apply_inverse
from bevtraj.model.scaling import output_scale
from bevtraj.model.scene_encoder.bda import BEVDeformableAggregation
from bevtraj.model.scene_encoder.config import EncoderConfig
from bevtraj.model.scene_encoder.dense_future import DenseFuture
from bevtraj.model.scene_encoder.pointnet import PointNetEncoder
from bevtraj.model.scene_encoder.pre_encoder import PreEncoder
from bevtraj.model.scene_encoder.target_patch import TargetPatch
from bevtraj.model.validate import all_finite
from bevtraj.nn.local_attention import LocalSelfAttention
from bevtraj.nn.mlp import MLP
from bevtraj.nn.positional import sine_embedding


@dataclass
class SceneContext:
    """Output of :class:`SceneContextEncoder`.

    Attributes:
        agent_features: (B, N, D) scene context C (zero for invalid agents).
        agent_mask: (B, N) bool: real agents with at least one valid past step.
        dense_future: (B, N, T, 4) target-frame x, y, vx, vy for every agent (zero where invalid).
        bda_tokens: (B, Nm, D) BDA tokens after local attention (Nm = 0 without BDA).
        bda_positions: (B, Nm, 2) their positions, target-frame metres.
        bda_locations: Per BDA layer (B, Nm, heads, points, 2) deformable sampling locations, ego metres.
        agent_positions: (B, N, 2) last valid past position of each agent, target frame.
    """

    agent_features: torch.Tensor
    agent_mask: torch.Tensor
    dense_future: torch.Tensor
    bda_tokens: torch.Tensor
    bda_positions: torch.Tensor
    bda_locations: list[torch.Tensor]
    agent_positions: torch.Tensor


class LocalEncoderLayer(nn.Module):
    """Post-norm transformer layer with k-NN local self-attention (sine PE of positions on q and k)."""

    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.attn = LocalSelfAttention(d, cfg.local_heads, cfg.local_k, dropout=cfg.dropout)
        self.ffn = MLP(d, cfg.local_ffn_dim, d, activation=nn.ReLU, dropout=cfg.dropout)
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop = nn.Dropout(cfg.dropout)

    def forward(
        self, x: torch.Tensor, pos: torch.Tensor, pe: torch.Tensor, mask: torch.Tensor
    ) -> torch.Tensor:
        """(B, L, D) -> (B, L, D), zero at invalid tokens."""
        x = self.norm1(x + self.drop(self.attn(x, pos, mask, query_pos=pe)))
        x = self.norm2(x + self.drop(self.ffn(x)))
        return torch.where(mask[..., None], x, torch.zeros_like(x))


def last_valid_position(agents_past: torch.Tensor, step_valid: torch.Tensor) -> torch.Tensor:
    """(B, N, t, F), (B, N, t) -> (B, N, 2) x, y at each agent's last valid step (0 if none)."""
    t = step_valid.shape[-1]
    steps = torch.arange(t, device=step_valid.device)
    last = torch.where(step_valid, steps, -1).max(-1).values.clamp(min=0)  # (B, N)
    xy = agents_past[..., [int(AgentFeature.X), int(AgentFeature.Y)]]  # (B, N, t, 2)
    pos = xy.gather(2, last[..., None, None].expand(-1, -1, 1, 2)).squeeze(2)
    return torch.where(step_valid.any(-1, keepdim=True), pos, torch.zeros_like(pos))


class SceneContextEncoder(nn.Module):
    """Encode agent histories and the BEV map into the scene context C.

    Args:
        cfg: :class:`EncoderConfig`.
    """

    def __init__(self, cfg: EncoderConfig) -> None:
        super().__init__()
        if cfg.use_bda and cfg.bda.d_model != cfg.d_model:
            raise ValueError(f"EncoderConfig.bda.d_model {cfg.bda.d_model} != d_model {cfg.d_model}")
        if cfg.d_model % 4 != 0:
            raise ValueError(f"EncoderConfig.d_model must be a multiple of 4, got {cfg.d_model}")
        self.cfg = cfg
        self.pre_encoder = PreEncoder(cfg)
        self.pointnet = PointNetEncoder(cfg.d_model, cfg.pointnet_layers)
        self.bda = BEVDeformableAggregation(cfg.bda) if cfg.use_bda else None
        self.target_patch = (
            TargetPatch(
                cfg.d_model,
                cfg.bda.value_dim or cfg.d_model,
                BEVGrid(range_m=cfg.bda.range_m, size=cfg.bda.grid_size),
                cfg.target_patch,
                cfg.target_patch_m,
            )
            if cfg.use_bda and cfg.target_patch > 0
            else None
        )
        self.layers = nn.ModuleList(LocalEncoderLayer(cfg) for _ in range(cfg.local_layers))
        self.dense_future = DenseFuture(
            cfg.d_model, cfg.future_steps, cfg.dropout, scale_m=output_scale(cfg.normalize)
        )

    def validate(self, batch: Batch, bev: torch.Tensor | None, num_maps: int | None = None) -> None:
        """Raise ValueError naming the first input tensor with a wrong shape, dtype or non-finite value."""
        cfg = self.cfg
        past = batch.agents_past
        if past.dim() != 4 or past.shape[2:] != (cfg.past_steps, cfg.num_agent_features):
            raise ValueError(
                f"batch.agents_past must be (B, N, {cfg.past_steps}, {cfg.num_agent_features}), "
                f"got {tuple(past.shape)}"
            )
        b, n = past.shape[:2]
        expected = {
            "agents_past_valid": (batch.agents_past_valid, (b, n, cfg.past_steps)),
            "agent_mask": (batch.agent_mask, (b, n)),
            "target_to_ego": (batch.target_to_ego, (b, 3)),
        }
        for name, (tensor, shape) in expected.items():
            if tuple(tensor.shape) != shape:
                raise ValueError(f"batch.{name} must have shape {shape}, got {tuple(tensor.shape)}")
        for name in ("agents_past_valid", "agent_mask"):
            if getattr(batch, name).dtype != torch.bool:
                raise ValueError(f"batch.{name} must be bool, got {getattr(batch, name).dtype}")
        for name in ("agents_past", "target_to_ego"):
            if not all_finite(getattr(batch, name)):
                raise ValueError(f"batch.{name} contains NaN or inf")
        if cfg.use_bda:
            if bev is None:
                raise ValueError("bev is required when EncoderConfig.use_bda is True")
            channels = cfg.bda.value_dim or cfg.d_model
            maps = b if num_maps is None else num_maps
            if bev.dim() != 4 or bev.shape[0] != maps or bev.shape[1] != channels:
                raise ValueError(f"bev must be ({maps}, C={channels}, H, W), got {tuple(bev.shape)}")
            if not all_finite(bev):
                raise ValueError("bev contains NaN or inf")

    def forward(
        self, batch: Batch, bev: torch.Tensor | None = None, frames: torch.Tensor | None = None
    ) -> SceneContext:
        """Encode a batch.

        Args:
            batch: Batch with agents_past (B, N, t, F), agents_past_valid (B, N, t), agent_mask (B, N),
                target_to_ego (B, 3).
            bev: (B, C, H, W) ego-frame BEV map (ignored / may be None when ``cfg.use_bda`` is
                False), or (F, C, H, W), one map per distinct sensor frame, with ``frames``.
            frames: (B,) int64 map of every window, or None (one map per window). The BDA tokens
                depend on the map only, so they are computed once per frame and shared.

        Returns:
            :class:`SceneContext`.
        """
        num_maps = None if frames is None else int(frames.max()) + 1
        self.validate(batch, bev, num_maps)
        return self.encode(batch, bev, frames)

    def encode(
        self, batch: Batch, bev: torch.Tensor | None = None, frames: torch.Tensor | None = None
    ) -> SceneContext:
        """:meth:`forward` without the input checks, for a caller that has made them
        (:class:`bevtraj.model.bevtraj.BEVTraj` validates the batch once at its entrance)."""
        past = batch.agents_past
        b, n = past.shape[:2]
        step_valid = batch.agents_past_valid & batch.agent_mask[..., None]
        agent_valid = step_valid.any(-1)

        steps = self.pre_encoder(past, step_valid)
        agents = self.pointnet(steps, step_valid)  # A (B, N, D)
        agent_pos = last_valid_position(past, step_valid)
        if self.target_patch is not None and bev is not None:  # the target is slot 0
            patch = self.target_patch(bev, batch.target_to_ego, frames)
            agents = torch.cat((agents[:, :1] + patch[:, None], agents[:, 1:]), 1)

        if self.bda is not None and bev is not None:
            out = self.bda(bev)
            if frames is not None:
                out = out.select(frames)
            tokens = torch.cat((agents, out.tokens), 1)
            bda_pos = se2_apply_inverse(batch.target_to_ego.to(out.positions_ego.dtype), out.positions_ego)
            pos = torch.cat((agent_pos, bda_pos), 1)
            bda_valid = torch.ones(bda_pos.shape[:2], dtype=torch.bool, device=bda_pos.device)
            mask = torch.cat((agent_valid, bda_valid), 1)
            locations = out.locations
        else:
            tokens, pos, mask, locations = agents, agent_pos, agent_valid, []
            bda_pos = agent_pos.new_zeros(b, 0, 2)

        pe = sine_embedding(pos, self.cfg.d_model, self.cfg.pe_temperature, self.cfg.position_scale_m)
        x = torch.where(mask[..., None], tokens, torch.zeros_like(tokens))
        for layer in self.layers:
            x = layer(x, pos, pe, mask)
        features, dense = self.dense_future(x[:, :n], agent_pos, agent_valid)
        return SceneContext(features, agent_valid, dense, x[:, n:], bda_pos, locations, agent_pos)
