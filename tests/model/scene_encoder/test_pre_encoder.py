"""Pre-Encoder and PointNet: masking, mixing in time and across agents, the ablation switch."""

from __future__ import annotations

import numpy as np
import torch

from bevtraj.conventions import NUM_AGENT_FEATURES, PAST_STEPS
from bevtraj.model.scene_encoder.config import EncoderConfig
from bevtraj.model.scene_encoder.pointnet import PointNetEncoder, masked_max
from bevtraj.model.scene_encoder.pre_encoder import PreEncoder


def cfg(**kw: object) -> EncoderConfig:
    base: dict[str, object] = dict(d_model=16, pre_encoder_heads=2, pre_encoder_ffn_dim=32, dropout=0.0)
    base.update(kw)
    return EncoderConfig(**base)  # type: ignore[arg-type]


def inputs(b: int = 2, n: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    past = torch.randn(b, n, PAST_STEPS, NUM_AGENT_FEATURES)
    valid = torch.rand(b, n, PAST_STEPS) > 0.3
    valid[:, :, -1] = True
    valid[0, 2] = False  # a fully-invalid agent
    valid[1, 3:] = False  # padding
    return past, valid


def test_shapes_masking_and_no_nan() -> None:
    enc = PreEncoder(cfg()).eval()
    past, valid = inputs()
    out = enc(past, valid)
    assert out.shape == (2, 5, PAST_STEPS, 16)
    assert torch.isfinite(out).all()
    assert (out[~valid] == 0).all()
    assert (out[valid].abs().sum(-1) > 0).all()


def test_invalid_steps_and_padded_agents_do_not_matter() -> None:
    enc = PreEncoder(cfg()).eval()
    past, valid = inputs()
    ref = enc(past, valid)
    noisy = past.clone()
    noisy[~valid] = torch.randn(int((~valid).sum()), NUM_AGENT_FEATURES) * 100
    torch.testing.assert_close(enc(noisy, valid), ref)


def test_mixes_time_and_agents() -> None:
    enc = PreEncoder(cfg()).eval()
    past, valid = inputs()
    valid[0, 0] = True
    valid[0, 1] = True
    ref = enc(past, valid)
    moved = past.clone()
    moved[0, 0, 0] += 1.0  # an early step of agent 0 ...
    out = enc(moved, valid)
    assert not torch.allclose(out[0, 0, -1], ref[0, 0, -1])  # ... changes agent 0 at "now" (temporal)
    moved = past.clone()
    moved[0, 1, :] += 1.0  # agent 1 ...
    out = enc(moved, valid)
    assert not torch.allclose(out[0, 0], ref[0, 0])  # ... changes agent 0 (social)
    torch.testing.assert_close(out[1], ref[1])  # other samples untouched


def test_switch_off_is_just_the_embedding() -> None:
    enc = PreEncoder(cfg(use_pre_encoder=False))
    assert len(enc.temporal) == 0 and len(enc.social) == 0
    past, valid = inputs()
    want = (past @ enc.embed.weight.T + enc.embed.bias) * valid[..., None]
    torch.testing.assert_close(enc(past, valid), want)


def test_masked_max_against_numpy() -> None:
    x = torch.randn(3, 4, 6, 5)
    valid = torch.rand(3, 4, 6) > 0.5
    valid[0, 0] = False
    got = masked_max(x, valid, dim=-2).numpy()
    xn, vn = x.numpy(), valid.numpy()
    for i in range(3):
        for j in range(4):
            rows = xn[i, j][vn[i, j]]
            want = rows.max(0) if len(rows) else np.zeros(5)
            np.testing.assert_allclose(got[i, j], want)


def test_pointnet_ignores_invalid_steps_and_zeroes_empty_agents() -> None:
    pn = PointNetEncoder(16, 3).eval()
    x = torch.randn(2, 4, 7, 16)
    valid = torch.rand(2, 4, 7) > 0.4
    valid[..., 0] = True
    valid[1, 2] = False
    ref = pn(x, valid)
    assert ref.shape == (2, 4, 16)
    assert (ref[1, 2] == 0).all()
    x2 = x.clone()
    x2[~valid] = 1e3
    torch.testing.assert_close(pn(x2, valid), ref)
    perm = torch.randperm(7)
    torch.testing.assert_close(pn(x[:, :, perm], valid[:, :, perm]), ref)  # a set function of steps


def test_padded_agents_and_invalid_steps_are_never_keys() -> None:
    enc = PreEncoder(cfg()).eval()
    past, valid = inputs(n=5)
    valid[:, :, :4] = False  # nobody is valid at steps 0..3
    valid[1, 3:] = False
    small = enc(past[1:, :3], valid[1:, :3])
    big = enc(past[1:], valid[1:])
    torch.testing.assert_close(big[:, :3], small)  # padded agents 3, 4 are never social keys
    ref = enc(past, valid)
    with torch.no_grad():
        enc.time_pe[:4] += torch.randn(4, 16) * 10  # only tokens of invalid steps see these rows
    torch.testing.assert_close(enc(past, valid), ref)  # invalid steps are never temporal keys
