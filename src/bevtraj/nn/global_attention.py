"""Vanilla (global) multi-head attention from queries into every cell of an ego-frame BEV map.

The paper's runtime ablation (Table VII) compares its decoder's deformable attention with vanilla
attention over the whole BEV. :class:`GlobalAttention` is that alternative, a drop-in for
:class:`~bevtraj.nn.deformable_attention.DeformableAttention`: the same constructor arguments, the
same ``forward(query, reference, value, query_pos)`` and the same :class:`DeformableOutput`.
Every query attends to all H·W cells; with ``positional_keys`` the logits carry the same
content + position decomposition as the deformable module's explicit positional keys:

    logit(q, cell) = [q_c ‖ s(q) ⊙ PE(ref)] · [W_k v_cell + b_k ‖ PE(cell)] / sqrt(2 · head_dim)

(``q_c`` the projected query, ``s`` an MLP of the query, PE the sine encoding per head), otherwise
``q_c · k / sqrt(head_dim)``. Values are ``W_v v_cell + b_v``. The attention itself is
``torch.nn.functional.scaled_dot_product_attention`` (the fastest exact kernel PyTorch has on the
device), run over chunks of queries so the memory stays bounded; chunking changes no value.

A global attention has no sampling points: ``locations`` is each query's reference point, one per
head, with weight 1 (shape (B, Q, heads, 1, 2)), so code that plots or reshapes the locations works
unchanged. ``num_points`` and ``init_radius_m`` are accepted and ignored.

:func:`bev_attention` builds either module by name (``ModelConfig.decoder.bev_attention``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from bevtraj.geometry import BEVGrid
from bevtraj.nn.deformable_attention import DeformableAttention, DeformableOutput, head_dim
from bevtraj.nn.mlp import MLP
from bevtraj.nn.positional import sine_embedding

BEV_ATTENTIONS: tuple[str, ...] = ("deformable", "vanilla")
"""Names accepted by :func:`bev_attention`."""

MAX_LOGITS_PER_CHUNK = 1 << 25
"""Queries are processed in chunks of at most this many (query, head, cell) logits (128 MB float32)."""


class GlobalAttention(nn.Module):
    """Multi-head attention from every query to every BEV cell (see the module docstring).

    Args:
        d_model: Query / output size D (divisible by ``num_heads``).
        num_heads: Attention heads.
        num_points: Ignored (kept for the :class:`DeformableAttention` signature).
        grid: The BEV grid the value map covers (gives the cell positions).
        positional_keys: Add the positional terms to queries and keys.
        dropout: Dropout on the attention weights (training only).
        value_dim: Channels of the value map (default D).
        pe_temperature: Frequency base of the sine encodings.
        init_radius_m: Ignored.
    """

    def __init__(
        self,
        d_model: int,
        num_heads: int = 8,
        num_points: int = 6,
        grid: BEVGrid = BEVGrid(),  # noqa: B008 - frozen dataclass, safe default
        positional_keys: bool = True,
        dropout: float = 0.0,
        value_dim: int | None = None,
        pe_temperature: float = 20.0,
        init_radius_m: float | None = None,
    ) -> None:
        super().__init__()
        self.d_model = d_model
        self.num_heads = num_heads
        self.head_dim = head_dim("GlobalAttention", d_model, num_heads, positional_keys)
        self.grid = grid
        self.positional_keys = positional_keys
        self.pe_temperature = pe_temperature
        self.dropout = dropout
        self.value_dim = value_dim or d_model
        self.key_proj = nn.Linear(self.value_dim, d_model)
        self.value_proj = nn.Linear(self.value_dim, d_model)
        self.query_proj = nn.Linear(d_model, d_model)
        if positional_keys:
            self.pos_scale = MLP(d_model, d_model, d_model)
        self.out_proj = nn.Linear(d_model, d_model)

    def cell_positions(self, height: int, width: int, like: torch.Tensor) -> torch.Tensor:
        """(H * W, 2) ego-frame metres of every cell centre, row-major (the grid layout of geometry.py)."""
        r = self.grid.range_m
        x = r - (torch.arange(height, device=like.device, dtype=like.dtype) + 0.5) * (2.0 * r / height)
        y = r - (torch.arange(width, device=like.device, dtype=like.dtype) + 0.5) * (2.0 * r / width)
        return torch.stack(torch.meshgrid(x, y, indexing="ij"), dim=-1).reshape(-1, 2)

    def forward(
        self,
        query: torch.Tensor,
        reference: torch.Tensor,
        value: torch.Tensor,
        query_pos: torch.Tensor | None = None,
        value_index: torch.Tensor | None = None,
    ) -> DeformableOutput:
        """Attend from every query to every cell of ``value``.

        Args:
            query: (B, Q, D) content queries.
            reference: (B, Q, 2) ego-frame reference points in metres (positional queries).
            value: (B, C, H, W) BEV map (C = value_dim) in the ego frame (any memory format).
            query_pos: (B, Q, D) positional query added to ``query``, or None.
            value_index: (B,) int64 row of ``value`` that each batch row reads (``value`` then
                holds one map per distinct sensor frame), or None.

        Returns:
            :class:`DeformableOutput`: output (B, Q, D), locations (B, Q, heads, 1, 2) = the
            reference points, weights (B, Q, heads, 1) = 1.
        """
        b, nq, _ = query.shape
        nh, hd = self.num_heads, self.head_dim
        if value.dim() != 4 or value.shape[1] != self.value_dim:
            raise ValueError(
                f"GlobalAttention: value must be (B, {self.value_dim}, H, W), got {tuple(value.shape)}"
            )
        if value_index is not None:
            value = value.index_select(0, value_index)
        _, c, h, w = value.shape
        cells = value.permute(0, 2, 3, 1).reshape(b, h * w, c)  # free for a channels-last map

        def heads(x: torch.Tensor) -> torch.Tensor:  # (B, L, D) -> (B, heads, L, hd)
            return x.view(b, x.shape[1], nh, hd).transpose(1, 2)

        q = query if query_pos is None else query + query_pos
        q_h = heads(self.query_proj(q))
        k_h = heads(self.key_proj(cells))
        v_h = heads(self.value_proj(cells))
        if self.positional_keys:
            ref_pe = sine_embedding(reference, hd, self.pe_temperature, self.grid.range_m)  # (B, Q, hd)
            q_pos = heads(self.pos_scale(q)) * ref_pe[:, None]
            cell_xy = self.cell_positions(h, w, value)
            cell_pe = sine_embedding(cell_xy, hd, self.pe_temperature, self.grid.range_m)  # (H*W, hd)
            q_h = torch.cat((q_h, q_pos), dim=-1)
            k_h = torch.cat((k_h, cell_pe.to(k_h.dtype).expand(b, nh, -1, -1)), dim=-1)
            # Values padded to the query width: equal widths take PyTorch's fused (flash) kernel,
            # about 4x faster on CPU than the generic path for unequal ones; the pad adds zeros only.
            v_h = F.pad(v_h, (0, hd))
        p = self.dropout if self.training else 0.0
        chunk = max(1, MAX_LOGITS_PER_CHUNK // max(1, b * nh * h * w))
        parts = [
            F.scaled_dot_product_attention(q_h[:, :, i : i + chunk], k_h, v_h, dropout_p=p)[..., :hd]
            for i in range(0, nq, chunk)
        ]
        attended = torch.cat(parts, dim=2).transpose(1, 2).reshape(b, nq, self.d_model)
        locations = reference[:, :, None, None, :].expand(b, nq, nh, 1, 2)
        weights = reference.new_ones(b, nq, nh, 1)
        return DeformableOutput(self.out_proj(attended), locations, weights)


def bev_attention(
    kind: str,
    d_model: int,
    num_heads: int,
    num_points: int,
    *,
    grid: BEVGrid,
    positional_keys: bool = True,
    dropout: float = 0.0,
    pe_temperature: float = 20.0,
    value_dim: int | None = None,
) -> nn.Module:
    """The decoder's attention into the BEV: ``"deformable"`` (the paper's) or ``"vanilla"`` (global).

    Args:
        kind: One of :data:`BEV_ATTENTIONS`.
        d_model: Query / output size.
        num_heads: Heads.
        num_points: Sampling points per head (deformable only).
        grid: The BEV grid of the value map.
        positional_keys: The paper's explicit positional keys.
        dropout: Attention dropout.
        pe_temperature: Sine base of the positional encodings.
        value_dim: Channels of the value map (default ``d_model``).

    Returns:
        A module with ``forward(query, reference, value, query_pos) -> DeformableOutput``.

    Raises:
        ValueError: For an unknown ``kind``.
    """
    if kind not in BEV_ATTENTIONS:
        raise ValueError(f"bev_attention: kind must be one of {BEV_ATTENTIONS}, got {kind!r}")
    cls = DeformableAttention if kind == "deformable" else GlobalAttention
    return cls(
        d_model,
        num_heads,
        num_points,
        grid=grid,
        positional_keys=positional_keys,
        dropout=dropout,
        pe_temperature=pe_temperature,
        value_dim=value_dim,
    )


__all__ = ["BEV_ATTENTIONS", "MAX_LOGITS_PER_CHUNK", "GlobalAttention", "bev_attention"]
