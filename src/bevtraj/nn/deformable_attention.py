"""Multi-head deformable attention into an ego-frame BEV map (pure PyTorch, no compiled ops).

One module serves every place the model reads the BEV: the encoder's BDA and the decoder's SGCP,
ITP and ITR. Each query predicts, per head, ``num_points`` sampling offsets in METRES around its
ego-frame reference point; the value map is sampled bilinearly there (zero outside the map).

Two ways to weight the sampled points (softmax over the points of each head):
  * ``positional_keys=True`` (the paper's explicit positional keys): keys are
    [key content sampled at the point ‖ sine PE of the sampled point], queries are
    [projected query ‖ sine PE of the reference point scaled element-wise by an MLP of the query];
    logits are the dot products divided by sqrt(2 · head_dim).
  * ``positional_keys=False`` (Deformable-DETR): weights from a Linear on the query.

Definition of the sampled values / key content (unchanged from conv-then-sample): the 1x1
projection ``value_proj`` (weight W, bias b; head h owns output slice h) of the whole map, sampled
bilinearly with zero padding: ``sample(W x + b)(p) = W sample(x)(p) + b · m(p)``, where ``m(p)`` is
the summed bilinear weight of the in-map cells (1 inside the band of cell centres, falling to 0 over
the outer half cell, 0 outside the map), so the bias fades out at the border exactly as before.
Both steps are linear, so the module never projects the map (that cost H·W·C·parts·D per call):
it samples the RAW map once per (query, head, point) and projects afterwards, in the cheapest place:
the value projection after the attention-weighted sum over points (``W_v Σ a_p s_p + b_v Σ a_p m_p``,
a sum of per-point values), and the key projection moved onto the query
(``q · (W_k s_p + b_k m_p) = (W_k^T q) · s_p + (q · b_k) m_p``). The sine positional keys involve no
map-wide work. ``value_proj`` stays a Conv2d, so checkpoints load unchanged. A channels-last value
map saves the module one transpose of the map per call.
"""

from __future__ import annotations

import math
from typing import NamedTuple, cast

import torch
from torch import nn

from bevtraj.geometry import BEVGrid
from bevtraj.nn.bev_sampling import bev_cells, bilinear_taps, gather_taps
from bevtraj.nn.mlp import MLP
from bevtraj.nn.positional import sine_embedding


class DeformableOutput(NamedTuple):
    """Result of :class:`DeformableAttention`.

    Attributes:
        output: (B, Q, D) attention result after the output projection (no residual, no norm).
        locations: (B, Q, heads, points, 2) ego-frame metres where the BEV was sampled.
        weights: (B, Q, heads, points) attention weights (each head's points sum to 1).
    """

    output: torch.Tensor
    locations: torch.Tensor
    weights: torch.Tensor


def head_dim(owner: str, d_model: int, num_heads: int, positional_keys: bool) -> int:
    """``d_model // num_heads``, checked: divisible, and a multiple of 4 with positional keys (sine PE).

    Raises:
        ValueError: Naming ``owner`` and the sizes.
    """
    if d_model % num_heads != 0:
        raise ValueError(f"{owner}: d_model {d_model} not divisible by num_heads {num_heads}")
    size = d_model // num_heads
    if positional_keys and size % 4 != 0:
        raise ValueError(f"{owner}: positional keys need head_dim % 4 == 0, got {size}")
    return size


class DeformableAttention(nn.Module):
    """Deformable cross-attention from queries into a BEV value map.

    Args:
        d_model: Query / output size D (divisible by ``num_heads``).
        num_heads: Attention heads; each samples its own points from its own channel slice.
        num_points: Sampling points per head.
        grid: The BEV grid the value map covers (metres <-> grid_sample mapping).
        positional_keys: Use the paper's explicit positional keys (see the module docstring).
        dropout: Dropout on the attention weights.
        value_dim: Channels of the value map (default D).
        pe_temperature: Frequency base of the sine encodings of positional keys and queries.
        init_radius_m: Initial offsets put point p of head h at radius (p + 1) · init_radius_m in
            direction 2π h / heads (default one grid cell).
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
        self.num_points = num_points
        self.head_dim = head_dim("DeformableAttention", d_model, num_heads, positional_keys)
        self.grid = grid
        self.positional_keys = positional_keys
        self.pe_temperature = pe_temperature
        # With positional keys the BEV also provides key content: one 1x1 conv gives both.
        self.num_parts = 2 if positional_keys else 1
        self.value_proj = nn.Conv2d(value_dim or d_model, self.num_parts * d_model, kernel_size=1)
        self.offsets = nn.Linear(d_model, num_heads * num_points * 2)
        if positional_keys:
            self.query_proj = nn.Linear(d_model, d_model)
            self.pos_scale = MLP(d_model, d_model, d_model)
        else:
            self.attn_weights = nn.Linear(d_model, num_heads * num_points)
        self.out_proj = nn.Linear(d_model, d_model)
        self.dropout = nn.Dropout(dropout)
        self._reset_offsets(grid.cell_m if init_radius_m is None else init_radius_m)

    def _reset_offsets(self, radius: float) -> None:
        nn.init.zeros_(self.offsets.weight)
        angle = torch.arange(self.num_heads, dtype=torch.float32) * (2.0 * math.pi / self.num_heads)
        direction = torch.stack((angle.cos(), angle.sin()), -1)  # (H, 2)
        scale = torch.arange(1, self.num_points + 1, dtype=torch.float32) * radius  # (P,)
        bias = direction[:, None, :] * scale[None, :, None]  # (H, P, 2)
        with torch.no_grad():
            self.offsets.bias.copy_(bias.flatten())
        if not self.positional_keys:
            nn.init.zeros_(self.attn_weights.weight)
            nn.init.zeros_(self.attn_weights.bias)

    def forward(
        self,
        query: torch.Tensor,
        reference: torch.Tensor,
        value: torch.Tensor,
        query_pos: torch.Tensor | None = None,
        value_index: torch.Tensor | None = None,
    ) -> DeformableOutput:
        """Attend from every query to its sampled BEV points.

        Args:
            query: (B, Q, D) content queries.
            reference: (B, Q, 2) ego-frame reference points in metres.
            value: (B, C, H, W) BEV map (C = value_dim) in the ego frame (channels-last saves a copy).
            query_pos: (B, Q, D) positional query added to ``query`` before predicting offsets and
                weights, or None.
            value_index: (B,) int64 row of ``value`` that each batch row reads, with ``value`` then
                (M, C, H, W), one map per distinct sensor frame; None: row b reads map b.

        Returns:
            :class:`DeformableOutput` with output (B, Q, D), locations (B, Q, heads, points, 2),
            weights (B, Q, heads, points).
        """
        b, nq, _ = query.shape
        nh, npt, hd = self.num_heads, self.num_points, self.head_dim
        if value.dim() != 4 or value.shape[1] != self.value_proj.in_channels:
            raise ValueError(
                f"DeformableAttention: value must be (B, {self.value_proj.in_channels}, H, W), "
                f"got {tuple(value.shape)}"
            )
        _, c, h, w = value.shape
        q = query if query_pos is None else query + query_pos
        offsets = self.offsets(q).view(b, nq, nh, npt, 2)
        locations = reference[:, :, None, None, :] + offsets  # (B, Q, H, P, 2) metres

        # Head-major taps (heads, B, Q, P, 4) so every later product is a plain batched matmul.
        taps = bilinear_taps(
            locations.permute(2, 0, 1, 3, 4), self.grid, h, w, batch_dim=1, map_index=value_index
        )
        mass = taps.weight.sum(-1).to(value.dtype)  # (heads, B, Q, P) in-map bilinear mass
        cells = bev_cells(value)  # (B*h*w, C)
        proj_w = self.value_proj.weight.view(self.num_parts, nh, hd, c)
        proj_b = cast(torch.Tensor, self.value_proj.bias).view(self.num_parts, nh, 1, hd)

        def head_major(x: torch.Tensor) -> torch.Tensor:  # (B, Q, D) -> (heads, B*Q, hd)
            return x.view(b * nq, nh, hd).transpose(0, 1)

        raw: torch.Tensor | None = None
        if self.positional_keys:
            raw = gather_taps(cells, taps).view(nh * b * nq, npt, c)  # raw map samples
            q_content = head_major(self.query_proj(q))
            q_raw = torch.bmm(q_content, proj_w[1])  # (heads, B*Q, C): W_k^T q
            # (P x C) . C per query: a broadcast product, 2x faster than bmm of tiny matrices on CPU.
            logits = (raw * q_raw.view(nh * b * nq, 1, c)).sum(-1).view(nh, b * nq, npt)
            key_bias = (q_content * proj_b[1]).sum(-1, keepdim=True)  # (heads, B*Q, 1): q · b_k
            logits = logits + key_bias * mass.view(nh, b * nq, npt)
            logits = logits.view(nh, b, nq, npt).permute(1, 2, 0, 3)  # (B, Q, H, P)
            ref_pe = sine_embedding(reference, hd, self.pe_temperature, self.grid.range_m)  # (B, Q, hd)
            q_pos = self.pos_scale(q).view(b, nq, nh, hd) * ref_pe[:, :, None, :]
            k_pos = sine_embedding(locations, hd, self.pe_temperature, self.grid.range_m)
            logits = logits + torch.einsum("bqhd,bqhpd->bqhp", q_pos, k_pos)
            weights = (logits / math.sqrt(2.0 * hd)).softmax(-1)
        else:
            weights = self.attn_weights(q).view(b, nq, nh, npt).softmax(-1)

        attn = self.dropout(weights).permute(2, 0, 1, 3)  # (H, B, Q, P)
        if raw is None:  # gather and pool in one pass
            pooled = gather_taps(cells, taps, attn).view(nh, b * nq, c)  # Σ_p a_p s_p
        else:  # pool the samples already gathered for the keys (reads them once, contiguously)
            pooled = (attn.reshape(nh * b * nq, npt, 1) * raw).sum(1).view(nh, b * nq, c)
        attended = torch.bmm(pooled, proj_w[0].transpose(1, 2))  # (heads, B*Q, hd): W_v Σ a_p s_p
        attended = attended + (attn * mass).sum(-1).view(nh, b * nq, 1) * proj_b[0]
        attended = attended.transpose(0, 1).reshape(b, nq, self.d_model)
        return DeformableOutput(self.out_proj(attended), locations, weights)
