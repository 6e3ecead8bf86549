"""BEV Deformable Aggregation (BDA, paper Sec. III-A): compress the BEV map into N_m tokens.

DAB-Deformable-DETR-style: zero-initialised BA queries with reference positions kept in normalised
atanh space (position = tanh(raw) · R, so every reference stays inside the map). Per layer:
sine PE of the reference -> MLP = positional embedding; self-attention on query + pos;
deformable cross-attention into the BEV around the references; FFN; an MLP offset added to the raw
(atanh) references. A final MLP turns the queries into tokens. Post-norm residual blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from bevtraj.model.scene_encoder.config import BDAConfig
from bevtraj.nn.deformable_attention import DeformableAttention
from bevtraj.nn.mlp import MLP
from bevtraj.nn.positional import sine_embedding

_EDGE = 1.0 - 1e-4  # external references are clamped into the open tanh range before atanh


@dataclass
class BDAOutput:
    """Result of :class:`BEVDeformableAggregation`.

    Attributes:
        tokens: (B, Nq, D) BEV aggregated features.
        positions_ego: (B, Nq, 2) final reference positions, ego-frame metres (inside ±R).
        locations: Per layer (B, Nq, heads, points, 2) deformable sampling locations (ego metres).
        references: Per layer (B, Nq, 2) reference positions used by that layer (ego metres).
    """

    tokens: torch.Tensor
    positions_ego: torch.Tensor
    locations: list[torch.Tensor]
    references: list[torch.Tensor]

    def select(self, index: torch.Tensor) -> BDAOutput:
        """Rows ``index`` (B,) of every field: the maps' tokens for each window that shares them."""

        def pick(x: torch.Tensor) -> torch.Tensor:
            return x.index_select(0, index)

        return BDAOutput(
            pick(self.tokens),
            pick(self.positions_ego),
            [pick(x) for x in self.locations],
            [pick(x) for x in self.references],
        )


class BDALayer(nn.Module):
    """Self-attention, deformable cross-attention into the BEV, FFN; each with residual + LayerNorm."""

    def __init__(self, cfg: BDAConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.self_attn = nn.MultiheadAttention(d, cfg.num_heads, dropout=cfg.dropout, batch_first=True)
        self.cross_attn = DeformableAttention(
            d,
            cfg.num_heads,
            cfg.num_points,
            grid=cfg.grid,
            positional_keys=cfg.positional_keys,
            dropout=cfg.dropout,
            pe_temperature=cfg.pe_temperature,
            value_dim=cfg.value_dim or None,
        )
        self.ffn = MLP(d, cfg.ffn_dim, d, dropout=cfg.dropout)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop = nn.Dropout(cfg.dropout)
        # Offset in atanh space; a small last layer so refinement starts near the given references
        # (not zero: that would block the gradient to the MLP's hidden layers at the start).
        self.refine = MLP(d, d, 2, num_layers=3, activation=nn.ReLU)
        nn.init.normal_(self.refine.last.weight, std=1e-3)
        nn.init.zeros_(self.refine.last.bias)

    def forward(
        self,
        query: torch.Tensor,
        pos: torch.Tensor,
        reference_m: torch.Tensor,
        value: torch.Tensor,
        value_index: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One layer: returns (query (B, Q, D), atanh-space offset (B, Q, 2), locations).

        ``value_index`` (B,): the map row of ``value`` each batch row reads (see
        :class:`DeformableAttention`), or None.
        """
        # Paper: the positional embedding is added to the queries before the self-attention (values
        # included; with zero-initialised queries, v = query alone would make layer 0 a constant).
        qp = query + pos
        query = self.norm1(query + self.drop(self.self_attn(qp, qp, qp, need_weights=False)[0]))
        deform = self.cross_attn(query, reference_m, value, query_pos=pos, value_index=value_index)
        query = self.norm2(query + self.drop(deform.output))
        query = self.norm3(query + self.drop(self.ffn(query)))
        return query, self.refine(query), deform.locations


class BEVDeformableAggregation(nn.Module):
    """BDA: learnable (or given) references, iteratively refined, aggregating the BEV into tokens.

    Args:
        cfg: :class:`BDAConfig`.
    """

    def __init__(self, cfg: BDAConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        if d % 4 != 0:
            raise ValueError(f"BDAConfig.d_model must be a multiple of 4, got {d}")
        if not 0.0 < cfg.reference_init_extent < 1.0:
            raise ValueError(
                f"BDAConfig.reference_init_extent must be in (0, 1), got {cfg.reference_init_extent}"
            )
        self.range_m = float(cfg.range_m)
        # BA queries: learnable, zero-initialised (paper).
        self.query_embed = nn.Parameter(torch.zeros(cfg.num_queries, d))
        self.reference_raw: nn.Parameter | None = None
        if cfg.learnable_reference:
            extent = cfg.reference_init_extent
            init = torch.empty(cfg.num_queries, 2).uniform_(-extent, extent)
            self.reference_raw = nn.Parameter(torch.atanh(init))  # normalised atanh space
        self.pos_mlp = MLP(d, d, d)
        self.layers = nn.ModuleList(BDALayer(cfg) for _ in range(cfg.num_layers))
        self.out_mlp = MLP(d, d, d)

    def forward(
        self,
        value: torch.Tensor,
        reference_init: torch.Tensor | None = None,
        query_init: torch.Tensor | None = None,
        value_index: torch.Tensor | None = None,
    ) -> BDAOutput:
        """Aggregate ``value`` into tokens.

        Args:
            value: (B, C, H, W) BEV map in the ego frame (C = ``value_dim`` or D).
            reference_init: (B, Nq, 2) ego-frame metres to start from (clamped inside ±R), or None
                for the learnable ones.
            query_init: (B, Nq, D) initial queries, or None for the learnable zero-initialised ones.
            value_index: (B,) int64 row of ``value`` that each batch row reads (``value`` then holds
                M maps, one per distinct sensor frame), or None (row b reads map b).

        Returns:
            :class:`BDAOutput`: tokens (B, Nq, D), positions_ego (B, Nq, 2), per-layer locations.
        """
        b = value.shape[0] if value_index is None else value_index.shape[0]
        if reference_init is not None:
            norm = (reference_init / self.range_m).clamp(-_EDGE, _EDGE)
            raw = torch.atanh(norm)
        elif self.reference_raw is not None:
            raw = self.reference_raw.unsqueeze(0).expand(b, -1, -1)
        else:
            raise ValueError("BDA: reference_init is required when BDAConfig.learnable_reference is False")
        nq = raw.shape[1]
        if query_init is not None:
            query = query_init
        elif nq == self.cfg.num_queries:
            query = self.query_embed.unsqueeze(0).expand(b, -1, -1)
        else:
            raise ValueError(
                f"BDA: reference_init has {nq} queries but BDAConfig.num_queries is {self.cfg.num_queries}; "
                "pass query_init or match the config"
            )

        locations: list[torch.Tensor] = []
        references: list[torch.Tensor] = []
        for layer in self.layers:
            reference_m = torch.tanh(raw) * self.range_m
            pe = sine_embedding(reference_m, self.cfg.d_model, self.cfg.pe_temperature, self.range_m)
            pos = self.pos_mlp(pe)
            query, delta, locs = layer(query, pos, reference_m, value, value_index)
            raw = (raw.detach() if self.cfg.detach_reference else raw) + delta
            locations.append(locs)
            references.append(reference_m)
        positions = torch.tanh(raw) * self.range_m
        return BDAOutput(self.out_mlp(query), positions, locations, references)
