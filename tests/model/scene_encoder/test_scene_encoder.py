"""Scene context encoder: frames, padding invariance, permutation equivariance, gradients, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bevtraj.conventions import FUTURE_STEPS, NUM_AGENT_FEATURES, PAST_STEPS, AgentFeature
from bevtraj.data.schema import Batch
from bevtraj.geometry import SE2
from bevtraj.model.config import model_preset
from bevtraj.model.scene_encoder.config import BDAConfig, EncoderConfig
from bevtraj.model.scene_encoder.encoder import SceneContextEncoder, last_valid_position

D = 16


def cfg(**kw: object) -> EncoderConfig:
    base: dict[str, object] = dict(
        d_model=D,
        pre_encoder_heads=2,
        pre_encoder_ffn_dim=32,
        bda=BDAConfig(
            d_model=D,
            num_queries=8,
            num_layers=2,
            num_heads=2,
            num_points=2,
            ffn_dim=32,
            dropout=0.0,
            range_m=20.0,
            grid_size=8,
        ),
        local_layers=2,
        local_heads=2,
        local_k=4,
        local_ffn_dim=32,
        future_steps=FUTURE_STEPS,
        dropout=0.0,
    )
    base.update(kw)
    return EncoderConfig(**base)  # type: ignore[arg-type]


def make_batch(b: int = 2, n: int = 5, pad: int = 2, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    past = torch.randn(b, n, PAST_STEPS, NUM_AGENT_FEATURES, generator=g)
    past[..., :2] *= 10.0
    valid = torch.rand(b, n, PAST_STEPS, generator=g) > 0.3
    valid[:, 0] = True
    mask = torch.ones(b, n, dtype=torch.bool)
    if pad:
        mask[:, -pad:] = False
        valid[:, -pad:] = False
        past[:, -pad:] = 0.0
    past = past * valid[..., None]
    pose = torch.tensor([[3.0, -2.0, 0.7], [-5.0, 1.0, -2.5]])[:b]
    return Batch(
        agents_past=past,
        agents_past_valid=valid,
        agents_future=torch.zeros(b, n, FUTURE_STEPS, 4),
        agents_future_valid=torch.zeros(b, n, FUTURE_STEPS, dtype=torch.bool),
        agent_mask=mask,
        agent_types=torch.zeros(b, n, dtype=torch.long),
        ego_slot=torch.full((b,), -1),
        future_keyframe=torch.ones(b, FUTURE_STEPS, dtype=torch.bool),
        target_to_ego=pose,
        target_world=torch.zeros(b, 3, dtype=torch.float64),
    )


def replace(batch: Batch, **kw: torch.Tensor) -> Batch:
    fields = {k: getattr(batch, k) for k in batch.__dataclass_fields__}
    fields.update(kw)
    return Batch(**fields)


def test_shapes_and_target_frame_positions() -> None:
    enc = SceneContextEncoder(cfg()).eval()
    batch = make_batch()
    bev = torch.randn(2, D, 8, 8)
    out = enc(batch, bev)
    assert out.agent_features.shape == (2, 5, D)
    assert out.dense_future.shape == (2, 5, FUTURE_STEPS, 4)
    assert out.bda_tokens.shape == (2, 8, D) and out.bda_positions.shape == (2, 8, 2)
    assert len(out.bda_locations) == 2
    assert out.agent_mask.tolist() == [[True, True, True, False, False]] * 2
    assert (out.agent_features[~out.agent_mask] == 0).all()
    ego = enc.bda(bev).positions_ego  # type: ignore[misc]
    for i in range(2):
        pose = SE2.from_array(batch.target_to_ego[i].double().numpy())
        want = pose.inverse().apply_points(ego[i].detach().double().numpy())
        np.testing.assert_allclose(out.bda_positions[i].detach().numpy(), want, atol=1e-4)
    assert torch.isfinite(out.dense_future).all()


def test_last_valid_position() -> None:
    past = torch.randn(1, 3, 5, NUM_AGENT_FEATURES)
    valid = torch.tensor([[[1, 1, 0, 1, 0], [0, 0, 0, 0, 0], [1, 0, 0, 0, 0]]], dtype=torch.bool)
    got = last_valid_position(past, valid)
    xy = [int(AgentFeature.X), int(AgentFeature.Y)]
    torch.testing.assert_close(got[0, 0], past[0, 0, 3, xy])
    torch.testing.assert_close(got[0, 1], torch.zeros(2))
    torch.testing.assert_close(got[0, 2], past[0, 2, 0, xy])


@pytest.mark.parametrize("use_bda", [True, False])
def test_padded_agents_change_nothing(use_bda: bool) -> None:
    enc = SceneContextEncoder(cfg(use_bda=use_bda)).eval()
    bev = torch.randn(2, D, 8, 8) if use_bda else None
    small = make_batch(n=3, pad=0)
    big = make_batch(n=7, pad=4)
    garbage = torch.randn(2, 4, PAST_STEPS, NUM_AGENT_FEATURES) * 50
    big = replace(
        big,
        agents_past=torch.cat((small.agents_past, garbage), 1),
        agents_past_valid=torch.cat((small.agents_past_valid, torch.rand(2, 4, PAST_STEPS) > 0.5), 1),
    )
    # Slot 5: agent_mask True but no valid step -> must behave as padding too.
    mask = big.agent_mask.clone()
    mask[:, 5] = True
    valid = big.agents_past_valid.clone()
    valid[:, 5] = False
    big = replace(big, agent_mask=mask, agents_past_valid=valid)
    a, b = enc(small, bev), enc(big, bev)
    torch.testing.assert_close(b.agent_features[:, :3], a.agent_features)
    torch.testing.assert_close(b.dense_future[:, :3], a.dense_future)
    torch.testing.assert_close(b.bda_tokens, a.bda_tokens)
    assert not b.agent_mask[:, 3:].any()
    assert (b.agent_features[:, 3:] == 0).all() and (b.dense_future[:, 3:] == 0).all()


def test_permuting_non_target_agents_permutes_outputs() -> None:
    enc = SceneContextEncoder(cfg()).eval()
    batch = make_batch(n=6, pad=1)
    bev = torch.randn(2, D, 8, 8)
    perm = torch.tensor([0, 4, 2, 5, 1, 3])
    permuted = replace(
        batch,
        agents_past=batch.agents_past[:, perm],
        agents_past_valid=batch.agents_past_valid[:, perm],
        agent_mask=batch.agent_mask[:, perm],
    )
    a, b = enc(batch, bev), enc(permuted, bev)
    torch.testing.assert_close(b.agent_features, a.agent_features[:, perm])
    torch.testing.assert_close(b.dense_future, a.dense_future[:, perm])
    torch.testing.assert_close(b.bda_tokens, a.bda_tokens)


@pytest.mark.parametrize("use_pre_encoder", [True, False])
def test_every_parameter_gets_a_gradient(use_pre_encoder: bool) -> None:
    enc = SceneContextEncoder(cfg(use_pre_encoder=use_pre_encoder))
    out = enc(make_batch(), torch.randn(2, D, 8, 8))
    loss = out.agent_features.square().mean() + out.dense_future.square().mean()
    loss.backward()
    for name, p in enc.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_bad_input_raises_before_computing() -> None:
    enc = SceneContextEncoder(cfg())
    calls: list[int] = []
    enc.pre_encoder.register_forward_hook(lambda *_: calls.append(1))
    batch = make_batch()
    bev = torch.randn(2, D, 8, 8)
    bad_past = batch.agents_past.clone()
    bad_past[0, 0, 3, 1] = float("nan")
    with pytest.raises(ValueError, match="agents_past contains NaN"):
        enc(replace(batch, agents_past=bad_past), bev)
    with pytest.raises(ValueError, match="target_to_ego"):
        enc(replace(batch, target_to_ego=torch.full((2, 3), float("inf"))), bev)
    with pytest.raises(ValueError, match="target_to_ego"):
        enc(replace(batch, target_to_ego=torch.zeros(2, 2)), bev)
    with pytest.raises(ValueError, match="agents_past must be"):
        enc(replace(batch, agents_past=batch.agents_past[..., :5]), bev)
    with pytest.raises(ValueError, match="agent_mask"):
        enc(replace(batch, agent_mask=batch.agent_mask[:, :3]), bev)
    with pytest.raises(ValueError, match="agents_past_valid must be bool"):
        enc(replace(batch, agents_past_valid=batch.agents_past_valid.float()), bev)
    bad_bev = bev.clone()
    bad_bev[1, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="bev contains NaN"):
        enc(batch, bad_bev)
    with pytest.raises(ValueError, match="bev must be"):
        enc(batch, torch.randn(2, D + 1, 8, 8))
    with pytest.raises(ValueError, match="bev is required"):
        enc(batch, None)
    assert calls == []


def test_presets() -> None:
    paper, tiny = model_preset("paper").encoder, model_preset("tiny").encoder
    assert (paper.d_model, paper.bda.num_queries, paper.bda.num_layers, paper.local_layers) == (
        256,
        256,
        3,
        6,
    )
    assert (paper.bda.num_heads, paper.bda.num_points, paper.pre_encoder_layers) == (8, 6, 2)
    assert tiny.d_model == tiny.bda.d_model == 64
    enc = SceneContextEncoder(tiny).eval()
    out = enc(make_batch(), torch.randn(2, 64, 16, 16))
    assert out.agent_features.shape == (2, 5, 64) and out.bda_tokens.shape == (2, 32, 64)
    with pytest.raises(ValueError, match="unknown model preset 'huge'"):
        model_preset("huge")
    with pytest.raises(ValueError, match=r"bda\.d_model"):
        SceneContextEncoder(EncoderConfig(d_model=64))
