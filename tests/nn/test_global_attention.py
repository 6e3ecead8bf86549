"""Vanilla (global) BEV attention against an explicit per-cell softmax, and the decoder switch."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from bevtraj.geometry import BEVGrid
from bevtraj.model.config import model_preset, resolve
from bevtraj.model.decoder.itp import InitialTrajectoryPrediction
from bevtraj.model.decoder.itr import RefinementLayer
from bevtraj.nn import global_attention
from bevtraj.nn.deformable_attention import DeformableAttention
from bevtraj.nn.global_attention import GlobalAttention, bev_attention


def _sine(xy: np.ndarray, dim: int, temperature: float, range_m: float) -> np.ndarray:
    """positional.sine_embedding written out: x half then y half, (sin, cos) pairs per frequency."""
    freqs = temperature ** (-np.arange(dim // 4) / (dim // 4))
    out = []
    for coord in xy:
        for f in freqs:
            angle = coord / range_m * 2 * math.pi * f
            out += [math.sin(angle), math.cos(angle)]
    return np.array(out)


def _bruteforce(
    att: GlobalAttention, query: torch.Tensor, ref: torch.Tensor, value: torch.Tensor
) -> np.ndarray:
    """Loop over batch, query, head and cell; cell centres from the grid layout (row 0 = x = +R)."""
    layers = {"q": att.query_proj, "k": att.key_proj, "v": att.value_proj, "o": att.out_proj}
    lin = {
        n: (m.weight.detach().double().numpy(), m.bias.detach().double().numpy()) for n, m in layers.items()
    }
    b, nq, d = query.shape
    h, w = value.shape[2:]
    nh, hd, r = att.num_heads, att.head_dim, att.grid.range_m
    out = np.zeros((b, nq, d))
    for bi in range(b):
        cells = [
            (r - (i + 0.5) * 2 * r / h, r - (j + 0.5) * 2 * r / w, value[bi, :, i, j].double().numpy())
            for i in range(h)
            for j in range(w)
        ]
        for qi in range(nq):
            qv = query[bi, qi].double().numpy()
            qc = lin["q"][0] @ qv + lin["q"][1]
            scale = att.pos_scale(query[bi, qi][None]).detach().numpy()[0] if att.positional_keys else None
            heads = []
            for hh in range(nh):
                sl = slice(hh * hd, (hh + 1) * hd)
                logits, values = [], []
                for x, y, feat in cells:
                    k = (lin["k"][0] @ feat + lin["k"][1])[sl]
                    logit = qc[sl] @ k
                    if att.positional_keys:
                        ref_pe = _sine(ref[bi, qi].double().numpy(), hd, att.pe_temperature, r)
                        logit += (scale[sl] * ref_pe) @ _sine(np.array([x, y]), hd, att.pe_temperature, r)
                    logits.append(logit / math.sqrt((2 if att.positional_keys else 1) * hd))
                    values.append((lin["v"][0] @ feat + lin["v"][1])[sl])
                a = np.exp(np.array(logits) - max(logits))
                heads.append((a / a.sum()) @ np.array(values))
            out[bi, qi] = lin["o"][0] @ np.concatenate(heads) + lin["o"][1]
    return out


@pytest.mark.parametrize("positional_keys", [True, False])
def test_global_attention_matches_bruteforce(positional_keys: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    grid = BEVGrid(8.0, 4)
    att = GlobalAttention(8, num_heads=2, grid=grid, positional_keys=positional_keys, value_dim=3).double()
    query = torch.randn(2, 5, 8, dtype=torch.float64)
    ref = (torch.rand(2, 5, 2, dtype=torch.float64) - 0.5) * 16
    value = torch.randn(2, 3, 4, 3, dtype=torch.float64)  # H != W: the cell layout still holds
    want = _bruteforce(att, query, ref, value)
    got = att(query, ref, value)
    np.testing.assert_allclose(got.output.detach().numpy(), want, atol=1e-10)
    assert got.locations.shape == (2, 5, 2, 1, 2) and torch.equal(got.locations[:, :, 1, 0], ref)
    assert torch.equal(got.weights, torch.ones(2, 5, 2, 1, dtype=torch.float64))
    # Chunking the queries (here one query per chunk) changes no value; channels-last neither.
    monkeypatch.setattr(global_attention, "MAX_LOGITS_PER_CHUNK", 1)
    chunked = att(query, ref, value.contiguous(memory_format=torch.channels_last)).output
    torch.testing.assert_close(chunked, got.output, rtol=0, atol=1e-12)


def test_factory_and_decoder_switch() -> None:
    grid = BEVGrid(10.0, 8)
    assert isinstance(bev_attention("deformable", 16, 4, 2, grid=grid), DeformableAttention)
    assert isinstance(bev_attention("vanilla", 16, 4, 2, grid=grid), GlobalAttention)
    with pytest.raises(ValueError, match="kind must be one of"):
        bev_attention("sparse", 16, 4, 2, grid=grid)
    cfg = model_preset("tiny")
    cfg.decoder.bev_attention = "global"
    with pytest.raises(ValueError, match=r"decoder\.bev_attention"):
        resolve(cfg)


@pytest.mark.parametrize("steps_per_token", [1, 5])
def test_itp_itr_run_with_vanilla_attention(steps_per_token: int) -> None:
    cfg = model_preset("tiny")
    cfg.decoder.bev_attention = "vanilla"
    cfg.decoder.steps_per_token = steps_per_token
    cfg.bev_size = 8
    cfg = resolve(cfg)
    b, k, d, n = 2, cfg.num_modes, cfg.d_model, 3
    itp, itr = InitialTrajectoryPrediction(cfg), RefinementLayer(cfg)
    assert isinstance(itp.deform, GlobalAttention) and isinstance(itr.deform, GlobalAttention)
    bev = torch.randn(b, d, 8, 8)
    pose = torch.tensor([[1.0, 2.0, 0.3], [-4.0, 0.0, -1.0]])
    ctx, mask = torch.randn(b, n, d), torch.ones(b, n, dtype=torch.bool)
    velocity = torch.randn(b, 2)  # the tiny preset anchors on the constant-acceleration path
    out = itp(torch.randn(b, k, d), torch.randn(b, k, 2) * 10, ctx, mask, bev, pose, velocity)
    tokens = cfg.future_steps // steps_per_token
    assert out.embedding.shape == (b, k, tokens, d) and out.locations is not None
    refined = itr(out.embedding, out.traj[..., :2].detach(), ctx, mask, bev, pose)
    assert refined.traj.shape == (b, k, cfg.future_steps, 5) and torch.isfinite(refined.traj).all()
    assert refined.locations is not None and refined.locations.shape == (b, k, tokens, 4, 1, 2)
    # The references of the ITR queries are the previous means of each token's last step (ego frame).
    last = out.traj[:, :, steps_per_token - 1 :: steps_per_token, :2]
    c, s = pose[:, 2].cos()[:, None, None], pose[:, 2].sin()[:, None, None]
    ego_x = c * last[..., 0] - s * last[..., 1] + pose[:, 0, None, None]
    torch.testing.assert_close(refined.locations[..., 0, 0, 0], ego_x)


@pytest.mark.parametrize("kind", ["deformable", "vanilla"])
def test_value_index_reads_the_shared_map_like_a_per_window_copy(kind: str) -> None:
    """Windows of one frame reading one map (value_index) = each window given its own copy."""
    torch.manual_seed(0)
    grid = BEVGrid(range_m=20.0, size=8)
    attn = bev_attention(kind, 16, 4, 3, grid=grid, value_dim=6)
    maps = torch.randn(2, 6, 8, 8, requires_grad=True)
    index = torch.tensor([1, 0, 1, 1])
    query = torch.randn(4, 5, 16)
    reference = torch.rand(4, 5, 2) * 30.0 - 15.0
    shared = attn(query, reference, maps, value_index=index)
    shared.output.square().sum().backward()
    grad_shared = maps.grad.clone()
    maps.grad = None
    copied = attn(query, reference, maps.index_select(0, index))
    copied.output.square().sum().backward()
    torch.testing.assert_close(shared.output, copied.output, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(shared.locations, copied.locations)
    torch.testing.assert_close(grad_shared, maps.grad, rtol=1e-5, atol=1e-6)
