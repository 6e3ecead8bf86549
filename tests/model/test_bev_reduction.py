"""The channels-last BEV reduction against the conv stack it stands for."""

from __future__ import annotations

import torch
from torch import nn

from bevtraj.model.bev_reduction import BEVReduction


def test_reduction_matches_the_conv_stack_forward_and_backward() -> None:
    torch.manual_seed(0)
    reduction = BEVReduction(6, 8, 2)
    reference = nn.Sequential(nn.Conv2d(6, 8, kernel_size=1), nn.GroupNorm(2, 8), nn.ReLU())
    reference.load_state_dict(reduction.state_dict())  # the same keys: checkpoints load either way
    bev = torch.randn(3, 6, 5, 7)
    ours, theirs = bev.clone().requires_grad_(), bev.clone().requires_grad_()
    out, expected = reduction(ours), reference(theirs)
    assert out.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-5)
    weight = torch.randn_like(expected)
    (out * weight).sum().backward()
    (expected * weight).sum().backward()
    torch.testing.assert_close(ours.grad, theirs.grad, rtol=1e-5, atol=1e-5)
    for (name, p), q in zip(reduction.named_parameters(), reference.parameters(), strict=True):
        torch.testing.assert_close(p.grad, q.grad, rtol=1e-5, atol=1e-5, msg=name)


def test_reduction_reads_a_channels_last_input() -> None:
    torch.manual_seed(1)
    reduction = BEVReduction(4, 8, 4)
    bev = torch.randn(2, 4, 6, 6)
    torch.testing.assert_close(reduction(bev.contiguous(memory_format=torch.channels_last)), reduction(bev))
