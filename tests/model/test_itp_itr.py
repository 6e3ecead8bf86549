"""ITP, ITR, the GMM head and the decoder stack: masks, frames of the reference points, residuals."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from bevtraj.conventions import NUM_AGENT_FEATURES, PAST_STEPS
from bevtraj.geometry import se2_apply
from bevtraj.model.config import ModelConfig, model_preset, resolve
from bevtraj.model.decoder.decoder import IterativeDeformableDecoder
from bevtraj.model.decoder.gmm_head import GMMHead
from bevtraj.model.decoder.itp import InitialTrajectoryPrediction
from bevtraj.model.decoder.itr import RefinementLayer

B, N, D, HW = 2, 5, 64, 16
POSE = torch.tensor([[5.0, -3.0, 0.7], [-10.0, 8.0, -2.4]])
MASK = torch.tensor([[True, True, True, False, False], [True, True, False, False, False]])


def _cfg(**kw: object) -> ModelConfig:
    # The paper's decoder structure (a token per step, absolute ITP means) at the tiny sizes; the
    # recipe switches have their own tests (test_decoder_tokens.py, test_anchor.py).
    tiny = model_preset("tiny")
    paper_decoder = replace(
        tiny.decoder, anchor="none", goal_offset="metres", cumulative=False, steps_per_token=1
    )
    return resolve(replace(tiny, normalize=False, decoder=paper_decoder, **kw))  # type: ignore[arg-type]


def _rand(*shape: int, seed: int = 0, scale: float = 1.0) -> torch.Tensor:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed)) * scale


def _garbage(context: torch.Tensor) -> torch.Tensor:
    return torch.where(MASK[..., None], context, torch.full_like(context, 1e3))


def test_gmm_head_constraints_and_residual() -> None:
    head = GMMHead(D, 60, cls_step_dim=4, sigma_min=0.05, rho_max=0.8)
    x = _rand(B, 3, 60, D, scale=30.0)
    traj, logits = head(x)
    assert traj.shape == (B, 3, 60, 5) and logits.shape == (B, 3)
    assert (traj[..., 2:4] >= 0.05).all() and (traj[..., 4].abs() <= 0.8).all()
    base = _rand(B, 3, 60, 2, seed=1)
    traj_b, logits_b = head(x, base=base)
    torch.testing.assert_close(traj_b[..., :2] - base, traj[..., :2])
    torch.testing.assert_close(traj_b[..., 2:], traj[..., 2:])
    torch.testing.assert_close(logits_b, logits)
    with pytest.raises(ValueError, match="rho_max"):
        GMMHead(D, 60, rho_max=1.0)


def test_itp_ignores_padded_context_and_references_goals_in_ego_frame() -> None:
    cfg = _cfg()
    itp = InitialTrajectoryPrediction(cfg).eval()
    k = cfg.num_modes
    q, goals, ctx, bev = (
        _rand(B, k, D),
        _rand(B, k, 2, seed=1, scale=15.0),
        _rand(B, N, D, seed=2),
        _rand(B, D, HW, HW, seed=3),
    )
    out = itp(q, goals, ctx, MASK, bev, POSE)
    assert out.embedding.shape == (B, k, 60, D) and out.traj.shape == (B, k, 60, 5)
    assert out.logits.shape == (B, k)
    out2 = itp(q, goals, _garbage(ctx), MASK, bev, POSE)
    torch.testing.assert_close(out.traj, out2.traj)
    torch.testing.assert_close(out.logits, out2.logits)
    # With zero offsets every sampling point sits on the goal, moved into the ego frame.
    torch.nn.init.zeros_(itp.deform.offsets.weight)
    torch.nn.init.zeros_(itp.deform.offsets.bias)
    loc = itp(q, goals, ctx, MASK, bev, POSE).locations
    assert loc is not None
    want = se2_apply(POSE, goals)[:, :, None, None, :].expand_as(loc)
    torch.testing.assert_close(loc, want)


def test_itr_refines_the_previous_means_at_their_ego_positions() -> None:
    cfg = _cfg()
    layer = RefinementLayer(cfg).eval()
    k = cfg.num_modes
    x, mu, ctx, bev = (
        _rand(B, k, 60, D),
        _rand(B, k, 60, 2, seed=1, scale=15.0),
        _rand(B, N, D, seed=2),
        _rand(B, D, HW, HW, seed=3),
    )
    out = layer(x, mu, ctx, MASK, bev, POSE)
    assert out.traj.shape == (B, k, 60, 5) and out.logits.shape == (B, k)
    out2 = layer(x, mu, _garbage(ctx), MASK, bev, POSE)
    torch.testing.assert_close(out.traj, out2.traj)
    # Zero (dx, dy) output -> the means are exactly the previous ones.
    with torch.no_grad():
        layer.head.reg.last.weight[:2].zero_()
        layer.head.reg.last.bias[:2].zero_()
    torch.testing.assert_close(layer(x, mu, ctx, MASK, bev, POSE).traj[..., :2], mu)
    torch.nn.init.zeros_(layer.deform.offsets.weight)
    torch.nn.init.zeros_(layer.deform.offsets.bias)
    loc = layer(x, mu, ctx, MASK, bev, POSE).locations
    assert loc is not None and loc.shape[:3] == (B, k, 60)
    torch.testing.assert_close(loc, se2_apply(POSE, mu)[:, :, :, None, None, :].expand_as(loc))


def test_itr_mixes_steps_and_modes() -> None:
    cfg = _cfg()
    layer = RefinementLayer(cfg).eval()
    k = cfg.num_modes
    x, mu, ctx, bev = (
        _rand(B, k, 60, D),
        _rand(B, k, 60, 2, seed=1),
        _rand(B, N, D, seed=2),
        _rand(B, D, HW, HW, seed=3),
    )
    base = layer(x, mu, ctx, MASK, bev, POSE).traj
    x2 = x.clone()
    x2[:, 0, 0] += 5.0  # perturb mode 0, step 0 only
    changed = layer(x2, mu, ctx, MASK, bev, POSE).traj
    assert not torch.allclose(base[:, 0, 30], changed[:, 0, 30])  # temporal attention: other steps
    assert not torch.allclose(base[:, 1, 0], changed[:, 1, 0])  # mode attention: other modes


@pytest.mark.parametrize("sgcp", [True, False])
def test_decoder_stack_outputs_and_detached_references(sgcp: bool) -> None:
    cfg = _cfg(sgcp=sgcp)
    dec = IterativeDeformableDecoder(cfg)
    past = _rand(B, PAST_STEPS, NUM_AGENT_FEATURES)
    valid = torch.ones(B, PAST_STEPS, dtype=torch.bool)
    out = dec(past, valid, POSE, _rand(B, N, D, seed=2), MASK, _rand(B, D, HW, HW, seed=3))
    assert len(out.trajs) == len(out.logits) == 1 + cfg.decoder.num_refine_layers
    assert len(out.itr_locations) == cfg.decoder.num_refine_layers
    assert out.itp_locations is not None
    if sgcp:
        assert out.goals is not None and out.goal_fde is not None
        assert not out.references.requires_grad
        torch.testing.assert_close(out.references, out.goals.detach())
    else:
        assert out.goals is None and out.goal_fde is None
        assert out.references.requires_grad  # learnable anchors


def test_decoder_without_bev_skips_deformable_attention() -> None:
    cfg = _cfg(use_bev=False)
    dec = IterativeDeformableDecoder(cfg)
    assert not any("deform" in n or "bda" in n for n, _ in dec.named_parameters())
    past = _rand(B, PAST_STEPS, NUM_AGENT_FEATURES)
    out = dec(past, torch.ones(B, PAST_STEPS, dtype=torch.bool), POSE, _rand(B, N, D, seed=2), MASK, None)
    assert out.itp_locations is None and out.itr_locations == []
    assert out.trajs[-1].shape == (B, cfg.num_modes, 60, 5)
