"""Target-centred BEV patch: a switch beyond the paper (``model.encoder.target_patch``).

In the paper the encoder's BEV reaches the target only through the BDA tokens its local attention
picks (k nearest of agents + tokens). This module samples the encoder's BEV map on a square of
``cells x cells`` points in the target frame (``R`` = ``target_patch_m``: x from -R/2 to 3R/2 ahead,
y from -R to R), encodes the patch with two strided convolutions and adds the resulting D-vector to
the target's agent feature (slot 0). The last layer starts at zero, so at initialisation the model
computes what it computes without the patch.
"""

from __future__ import annotations

import torch
from torch import nn

from bevtraj.geometry import BEVGrid, se2_apply
from bevtraj.nn.bev_sampling import bev_cells, bilinear_taps, gather_taps

DOWNSAMPLE = 4
"""Two stride-2 convolutions: ``cells`` must be a multiple of this."""


def patch_points(cells: int, half_m: float) -> torch.Tensor:
    """(cells * cells, 2) target-frame cell centres, row-major: row i along x, column j along y."""
    step = 2.0 * half_m / cells
    centre = (torch.arange(cells, dtype=torch.float32) + 0.5) * step
    xs, ys = centre - 0.5 * half_m, centre - half_m
    return torch.stack(torch.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)


class TargetPatch(nn.Module):
    """Encode the BEV around the target into one feature vector.

    Args:
        d_model: Output size D.
        value_dim: Channels C of the BEV map it samples.
        grid: The grid the BEV map covers.
        cells: Patch points per side (a multiple of 4).
        half_m: Half side R of the patch in metres.
    """

    def __init__(self, d_model: int, value_dim: int, grid: BEVGrid, cells: int, half_m: float) -> None:
        super().__init__()
        if cells < DOWNSAMPLE or cells % DOWNSAMPLE:
            raise ValueError(f"target_patch must be a positive multiple of {DOWNSAMPLE}, got {cells}")
        if not half_m > 0:
            raise ValueError(f"target_patch_m must be > 0, got {half_m}")
        self.grid = grid
        self.cells = cells
        self.points: torch.Tensor
        self.register_buffer("points", patch_points(cells, half_m), persistent=False)
        side = cells // DOWNSAMPLE
        self.net = nn.Sequential(
            nn.Conv2d(value_dim, d_model, 3, stride=2, padding=1),
            nn.GELU(),
            nn.Conv2d(d_model, d_model, 3, stride=2, padding=1),
            nn.GELU(),
            nn.Flatten(),
            nn.Linear(d_model * side * side, d_model),
        )
        out = self.net[-1]
        assert isinstance(out, nn.Linear)
        nn.init.zeros_(out.weight)
        nn.init.zeros_(out.bias)

    def sample(
        self, bev: torch.Tensor, target_to_ego: torch.Tensor, frames: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, C, cells, cells) bilinear samples of ``bev`` (B or F maps, see ``frames``) on the patch."""
        b = target_to_ego.shape[0]
        points = se2_apply(target_to_ego.to(bev.dtype), self.points.to(bev.dtype).expand(b, -1, -1))
        taps = bilinear_taps(points, self.grid, bev.shape[2], bev.shape[3], map_index=frames)
        samples = gather_taps(bev_cells(bev), taps)  # (B, cells * cells, C)
        return samples.view(b, self.cells, self.cells, -1).permute(0, 3, 1, 2)

    def forward(
        self, bev: torch.Tensor, target_to_ego: torch.Tensor, frames: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Patch feature of every window.

        Args:
            bev: (B, C, H, W) ego-frame map, or (F, C, H, W) with ``frames``.
            target_to_ego: (B, 3) target pose in the ego frame.
            frames: (B,) int64 map row of every window, or None.

        Returns:
            (B, D) feature, zero at initialisation.
        """
        return self.net(self.sample(bev, target_to_ego, frames))
