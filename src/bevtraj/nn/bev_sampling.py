"""Bilinear sampling of an ego-frame BEV map at metric points.

Two implementations of the same sampling (bilinear, zero padding, align_corners=False, the layout
of :class:`~bevtraj.geometry.BEVGrid`):
  * :func:`sample_bev`: ``grid_sample`` (the one place it is called); simple, any map layout.
  * :func:`bilinear_taps` + :func:`gather_taps`: explicit neighbours and weights gathered from a
    channels-last cell table with ``embedding_bag``. Several times faster when many points read
    many channels (deformable attention), and it can fold a weighted sum over points into the
    gather. Gradients flow to the table and, through the weights, to the points (as grid_sample).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from bevtraj.geometry import BEVGrid


def sample_bev(value: torch.Tensor, points_ego: torch.Tensor, grid: BEVGrid) -> torch.Tensor:
    """Bilinearly sample ``value`` at ego-frame points (zero outside the map, align_corners=False).

    Args:
        value: (B, C, H, W) BEV map laid out as :class:`~bevtraj.geometry.BEVGrid` documents.
        points_ego: (B, ..., 2) ego-frame metres.
        grid: The grid the map covers (its ``range_m``; H and W may differ from ``grid.size``).

    Returns:
        (B, ..., C) sampled features.
    """
    if value.dim() != 4:
        raise ValueError(f"sample_bev: value must be (B, C, H, W), got {tuple(value.shape)}")
    if points_ego.shape[0] != value.shape[0] or points_ego.shape[-1] != 2:
        raise ValueError(
            f"sample_bev: points_ego must be (B={value.shape[0]}, ..., 2), got {tuple(points_ego.shape)}"
        )
    b, c = value.shape[:2]
    lead = points_ego.shape[1:-1]
    uv = grid.ego_to_grid(points_ego).reshape(b, 1, -1, 2).to(value.dtype)
    out = F.grid_sample(value, uv, mode="bilinear", padding_mode="zeros", align_corners=False)
    return out.reshape(b, c, -1).transpose(1, 2).reshape(b, *lead, c)


class BilinearTaps(NamedTuple):
    """The four bilinear neighbours of each sampling point, as rows of a (B * H * W, C) cell table.

    Attributes:
        cell: (..., 4) int64 row ``b * H * W + row * W + col`` of each neighbouring cell centre
            (clamped into the map for a neighbour outside it, whose weight is 0).
        weight: (..., 4) its bilinear weight; 0 for neighbours outside the map (zero padding).
    """

    cell: torch.Tensor
    weight: torch.Tensor


def bilinear_taps(
    points_ego: torch.Tensor,
    grid: BEVGrid,
    height: int,
    width: int,
    batch_dim: int = 0,
    map_index: torch.Tensor | None = None,
) -> BilinearTaps:
    """Bilinear neighbours and weights of ego-frame points, weighted exactly as ``grid_sample`` does.

    ``weight.sum(-1)`` is the in-map mass of each point (what :func:`sample_bev` returns on a map of
    ones): 1 inside the band of cell centres, falling to 0 over the outer half cell, 0 outside.

    Args:
        points_ego: (..., 2) ego-frame metres with the batch axis B at ``batch_dim``.
        grid: The grid the map covers (its ``range_m``).
        height: Rows H of the sampled map.
        width: Columns W of the sampled map.
        batch_dim: Axis of ``points_ego`` that indexes the map's batch.
        map_index: (B,) int64 map row that each entry of the batch axis reads, or None (entry b
            reads map b). Lets windows of one sensor frame read one shared map.

    Returns:
        :class:`BilinearTaps` with cell and weight (..., 4), neighbours ordered
        (row0, col0), (row0, col1), (row1, col0), (row1, col1).
    """
    if points_ego.dim() < 2 or points_ego.shape[-1] != 2 or not 0 <= batch_dim < points_ego.dim() - 1:
        raise ValueError(
            f"bilinear_taps: points_ego must be (..., 2) with batch axis {batch_dim}, "
            f"got {tuple(points_ego.shape)}"
        )
    uv = grid.ego_to_grid(points_ego)
    # grid_sample's un-normalisation (align_corners=False): u runs along columns, v along rows.
    # Non-finite points are moved off the map (they read nothing, as in grid_sample).
    off = -2.0
    col = (((uv[..., 0] + 1.0) * width - 1.0) / 2.0).nan_to_num(off, off, off)
    row = (((uv[..., 1] + 1.0) * height - 1.0) / 2.0).nan_to_num(off, off, off)
    col0, row0 = col.floor(), row.floor()
    f_col, f_row = col - col0, row - row0  # floor has zero gradient: d weight / d point as grid_sample
    # Per-axis weights of the low / high neighbour, zero where that neighbour is off the map.
    c_lo = (1.0 - f_col) * ((col0 >= 0) & (col0 <= width - 1))
    c_hi = f_col * ((col0 >= -1) & (col0 <= width - 2))
    r_lo = (1.0 - f_row) * ((row0 >= 0) & (row0 <= height - 1))
    r_hi = f_row * ((row0 >= -1) & (row0 <= height - 2))
    weight = torch.stack((r_lo * c_lo, r_lo * c_hi, r_hi * c_lo, r_hi * c_hi), -1)
    # Clamped indices stay valid rows; where clamping moved one, its weight is already zero.
    c0, c1 = col0.clamp(0, width - 1).long(), (col0 + 1).clamp(0, width - 1).long()
    r0, r1 = row0.clamp(0, height - 1).long(), (row0 + 1).clamp(0, height - 1).long()
    shape = [1] * col.dim()
    shape[batch_dim] = -1
    rows = torch.arange(points_ego.shape[batch_dim], device=col.device) if map_index is None else map_index
    first = (rows.long() * (height * width)).view(shape)
    r0, r1 = r0 * width + first, r1 * width + first
    cell = torch.stack((r0 + c0, r0 + c1, r1 + c0, r1 + c1), -1)
    return BilinearTaps(cell, weight)


def bev_cells(value: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) map -> (B * H * W, C) cell table for :func:`gather_taps` (no copy if channels-last)."""
    if value.dim() != 4:
        raise ValueError(f"bev_cells: value must be (B, C, H, W), got {tuple(value.shape)}")
    return value.permute(0, 2, 3, 1).contiguous().view(-1, value.shape[1])


def gather_taps(cells: torch.Tensor, taps: BilinearTaps, pool: torch.Tensor | None = None) -> torch.Tensor:
    """Bilinear samples from a cell table, optionally summed over a points axis with weights.

    ``gather_taps(bev_cells(value), bilinear_taps(points, grid, H, W))`` equals
    ``sample_bev(value, points, grid)``; with ``pool`` (..., P) it equals
    ``(pool[..., None] * samples).sum(-2)`` for taps (..., P, 4), without materialising the samples.
    The taps may be permuted / reshaped freely (their leading axes only set the output layout).

    Args:
        cells: (B * H * W, C) cell table from :func:`bev_cells`.
        taps: cell / weight (..., 4) from :func:`bilinear_taps`.
        pool: None, or (..., P) weights matching the taps' leading axes.

    Returns:
        (..., C) samples, or (...[:-1], C) pooled over P when ``pool`` is given; contiguous.
    """
    cell, weight = taps
    lead = cell.shape[:-1]
    if pool is not None:
        if pool.shape != lead:
            raise ValueError(f"gather_taps: pool must be {tuple(lead)} (the taps), got {tuple(pool.shape)}")
        weight = weight * pool.unsqueeze(-1)
        lead = lead[:-1]
    bags = cell.reshape(lead.numel(), -1)
    weight = weight.reshape(bags.shape).to(cells.dtype)
    out = F.embedding_bag(bags, cells, per_sample_weights=weight, mode="sum")
    return out.view(*lead, cells.shape[-1])
