"""``decoder.goal_center="learned"``: the center starts at the constant-velocity end point, the
goals (SGCP) or anchors (SGCP off) are offsets from it, only its own loss trains it, and a center
without goal anchoring is refused."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from test_bevtraj import make_batch, tiny

from bevtraj.conventions import DT, FUTURE_STEPS
from bevtraj.model.bevtraj import BEVTraj
from bevtraj.model.config import ModelConfig, resolve
from bevtraj.model.decoder.anchor import LearnedCenter, constant_velocity_end, current_velocity
from bevtraj.model.losses import final_position


def _learned(**kw: object) -> ModelConfig:
    cfg = tiny(**kw)
    return replace(cfg, decoder=replace(cfg.decoder, goal_center="learned"))


def test_center_starts_at_constant_velocity_end() -> None:
    g = torch.Generator().manual_seed(0)
    center = LearnedCenter(16, 10.0, FUTURE_STEPS, DT)
    h, feat, vel = (
        torch.randn(5, 16, generator=g),
        torch.randn(5, 16, generator=g),
        torch.randn(5, 2, generator=g),
    )
    torch.testing.assert_close(center(h, feat, vel), vel * (FUTURE_STEPS * DT))


@pytest.mark.parametrize("sgcp", [True, False])
def test_learned_center_at_init_equals_the_constant_velocity_model(sgcp: bool) -> None:
    """Same weights plus a zero-initialised center: the same goals, trajectories and probabilities."""
    torch.manual_seed(0)
    cv_model = BEVTraj(tiny(sgcp=sgcp, use_bev=False)).eval()
    model = BEVTraj(_learned(sgcp=sgcp, use_bev=False)).eval()
    missing, unexpected = model.load_state_dict(cv_model.state_dict(), strict=False)
    assert not unexpected and missing and all(".center." in key for key in missing)
    batch = make_batch(b=3)
    with torch.no_grad():
        want, got = cv_model(batch), model(batch)
    torch.testing.assert_close(got.trajs, want.trajs)
    torch.testing.assert_close(got.probs, want.probs)
    if sgcp:
        assert got.goals is not None and want.goals is not None
        torch.testing.assert_close(got.goals, want.goals)
    assert got.aux is not None and want.aux is not None and want.aux.goal_center is None
    velocity = current_velocity(batch.agents_past[:, 0])
    torch.testing.assert_close(got.aux.goal_center, constant_velocity_end(velocity, FUTURE_STEPS, DT)[:, 0])


def test_center_loss_is_its_smooth_l1_error_and_only_it_trains_the_center() -> None:
    torch.manual_seed(1)
    model = BEVTraj(_learned(use_bev=False)).train()
    with torch.no_grad():  # move the center off the constant-velocity point
        model.decoder.sgcp.center.mlp.last.bias.copy_(torch.tensor([0.7, -0.4]))
    batch = make_batch(b=3, seed=2)
    pred = model(batch)
    losses = model.loss(pred, batch)
    assert pred.aux is not None and pred.aux.goal_center is not None
    center = pred.aux.goal_center.detach()
    final, has = final_position(batch.agents_future[:, 0, :, :2], batch.agents_future_valid[:, 0])
    per = []
    for b in range(center.shape[0]):
        if bool(has[b]):
            d = (center[b] - final[b]).abs()
            per.append(torch.where(d < 1.0, 0.5 * d * d, d - 0.5).sum())
    want = model.cfg.loss.center_weight * torch.stack(per).mean()
    torch.testing.assert_close(losses["center"].detach(), want)
    torch.testing.assert_close(
        losses["total"].detach(),
        sum(losses[k].detach() for k in ("goal", "center", "disp", "dense", "multi")),
    )
    params = list(model.decoder.sgcp.center.parameters())
    others = [l for k, l in losses.items() if k not in ("center", "total", "multi")]
    grads = torch.autograd.grad(sum(others), params, retain_graph=True, allow_unused=True)
    assert all(g is None or not g.any() for g in grads)  # goals read a detached center
    grads = torch.autograd.grad(losses["center"], params, allow_unused=True)
    assert grads[-1] is not None and grads[-1].abs().sum() > 0


def test_center_without_goal_anchoring_is_refused() -> None:
    cfg = _learned()
    with pytest.raises(ValueError, match=r"decoder\.goal_center"):
        resolve(replace(cfg, decoder=replace(cfg.decoder, anchor="none", goal_offset="metres")))
    with pytest.raises(ValueError, match=r"decoder\.goal_center"):
        resolve(replace(cfg, decoder=replace(cfg.decoder, goal_center="median")))
