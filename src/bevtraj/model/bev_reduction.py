"""The BEV channel reduction in front of the encoder's and the decoder's deformable attentions."""

from __future__ import annotations

from typing import cast

import torch
import torch.nn.functional as F
from torch import nn


class BEVReduction(nn.Sequential):
    """1x1 conv + GroupNorm + ReLU from C_bev to D channels, computed channels-last.

    The 1x1 conv is the same product as a linear layer over each cell's channel vector, so it runs
    as one on the channels-last view: the output comes out channels-last, the layout every
    deformable attention gathers from, without the transposing copy (forward and backward) that a
    channels-first conv then costs. The modules (and state-dict keys) stay those of the conv stack.
    """

    def __init__(self, in_channels: int, d_model: int, groups: int) -> None:
        super().__init__(
            nn.Conv2d(in_channels, d_model, kernel_size=1), nn.GroupNorm(groups, d_model), nn.ReLU()
        )

    def forward(self, bev: torch.Tensor) -> torch.Tensor:
        """(B, C_bev, H, W) -> (B, D, H, W), channels-last."""
        conv, norm, act = cast(nn.Conv2d, self[0]), self[1], self[2]
        cells = F.linear(bev.permute(0, 2, 3, 1), conv.weight.flatten(1), conv.bias)  # (B, H, W, D)
        out = act(norm(cells.permute(0, 3, 1, 2)))
        return out.contiguous(memory_format=torch.channels_last)  # a no-op where GroupNorm kept it
