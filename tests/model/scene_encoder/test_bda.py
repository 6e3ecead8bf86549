"""BEV Deformable Aggregation: references stay inside the map, refinement is DAB-style in atanh space,
external references / queries are honoured."""

from __future__ import annotations

import math

import pytest
import torch

from bevtraj.model.scene_encoder.bda import BEVDeformableAggregation
from bevtraj.model.scene_encoder.config import BDAConfig


def tiny(**kw: object) -> BDAConfig:
    base: dict[str, object] = dict(
        d_model=16,
        num_queries=6,
        num_layers=3,
        num_heads=2,
        num_points=2,
        ffn_dim=32,
        dropout=0.0,
        range_m=20.0,
        grid_size=8,
    )
    base.update(kw)
    return BDAConfig(**base)  # type: ignore[arg-type]


def test_shapes_and_ranges() -> None:
    cfg = tiny()
    bda = BEVDeformableAggregation(cfg)
    out = bda(torch.randn(2, 16, 8, 8))
    assert out.tokens.shape == (2, 6, 16)
    assert out.positions_ego.shape == (2, 6, 2)
    assert len(out.locations) == 3 and out.locations[0].shape == (2, 6, 2, 2, 2)
    init = torch.tanh(bda.reference_raw.detach()) * cfg.range_m
    assert init.abs().max() <= cfg.reference_init_extent * cfg.range_m + 1e-4
    torch.testing.assert_close(out.references[0], init.expand(2, -1, -1))


def test_refinement_adds_offsets_in_atanh_space() -> None:
    cfg = tiny()
    bda = BEVDeformableAggregation(cfg)
    with torch.no_grad():
        for i, layer in enumerate(bda.layers):
            layer.refine.last.weight.zero_()
            layer.refine.last.bias.copy_(torch.tensor([0.3 * (i + 1), -0.2]))
    out = bda(torch.randn(1, 16, 8, 8))
    raw0 = bda.reference_raw.detach()
    for i in range(3):
        shift = torch.tensor([0.3 * sum(range(1, i + 1)), -0.2 * i])
        want = torch.tanh(raw0 + shift) * cfg.range_m
        torch.testing.assert_close(out.references[i][0], want)
    want_final = torch.tanh(raw0 + torch.tensor([0.3 * 6, -0.6])) * cfg.range_m
    torch.testing.assert_close(out.positions_ego[0], want_final)


def test_refinement_stays_within_range_even_for_huge_offsets() -> None:
    cfg = tiny()
    bda = BEVDeformableAggregation(cfg)
    with torch.no_grad():
        for layer in bda.layers:
            layer.refine.last.weight.normal_(std=50.0)
            layer.refine.last.bias.fill_(30.0)
    out = bda(torch.randn(2, 16, 8, 8) * 10)
    for p in [*out.references, out.positions_ego]:
        assert torch.isfinite(p).all()
        assert p.abs().max() <= cfg.range_m


def test_external_reference_and_query_init() -> None:
    cfg = tiny(learnable_reference=False)
    bda = BEVDeformableAggregation(cfg).eval()
    assert bda.reference_raw is None
    with torch.no_grad():
        for layer in bda.layers:
            layer.refine.last.weight.zero_()
    ref = torch.tensor([[[3.0, -4.0], [10.0, 10.0], [-19.0, 0.5], [0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]])
    value = torch.randn(1, 16, 8, 8)
    out = bda(value, reference_init=ref)
    torch.testing.assert_close(out.positions_ego, ref, atol=1e-4, rtol=0)
    torch.testing.assert_close(out.references[0], ref, atol=1e-4, rtol=0)
    # Layer-0 sampling is centred on the given references (initial ring offsets average to zero).
    centre = out.locations[0].mean(dim=(2, 3))
    torch.testing.assert_close(centre, ref, atol=1e-3, rtol=0)
    out_q = bda(value, reference_init=ref, query_init=torch.randn(1, 6, 16))
    assert not torch.allclose(out_q.tokens, out.tokens)
    # Outside references are clamped inside the map.
    far = bda(value, reference_init=torch.full((1, 6, 2), 1e3))
    assert far.positions_ego.abs().max() <= cfg.range_m
    with pytest.raises(ValueError, match="reference_init is required"):
        bda(value)
    with pytest.raises(ValueError, match="num_queries"):
        bda(value, reference_init=ref[:, :3])


def test_reads_the_bev() -> None:
    bda = BEVDeformableAggregation(tiny()).eval()
    value = torch.randn(1, 16, 8, 8)
    a = bda(value).tokens
    b = bda(value * 2 + 1).tokens
    assert not torch.allclose(a, b)


def test_gradients_reach_references() -> None:
    bda = BEVDeformableAggregation(tiny())
    out = bda(torch.randn(2, 16, 8, 8))
    (out.tokens.square().mean() + out.positions_ego.square().mean()).backward()
    for name, p in bda.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert math.isfinite(float(bda.reference_raw.grad.abs().sum()))  # type: ignore[union-attr]
