"""Decoder tokens of several steps (``decoder.steps_per_token``) and goal anchoring (``decoder.anchor``).

Shapes of every stage, the ITR deformable references at each token's last step, the GMM head's
per-token layout and cumulative means, the configuration checks, and the anchored ITP / SGCP outputs
against :mod:`bevtraj.model.decoder.anchor`.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch
from torch import nn

from bevtraj.conventions import DT, FUTURE_STEPS, NUM_AGENT_FEATURES, PAST_STEPS, AgentFeature, BEVClass
from bevtraj.data.schema import Batch
from bevtraj.geometry import se2_apply
from bevtraj.model.bevtraj import BEVTraj
from bevtraj.model.config import ModelConfig, model_preset, resolve, validate_config
from bevtraj.model.decoder import GMMHead
from bevtraj.model.decoder.anchor import constant_acceleration_path
from bevtraj.prediction import Prediction

HW = 16
SPT = 5
TOKENS = FUTURE_STEPS // SPT


def make_batch(b: int = 2, n: int = 4, seed: int = 0) -> Batch:
    """Smooth random agent tracks in the target frame (a small copy of tests/model/test_bevtraj.py's)."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(-PAST_STEPS + 1, FUTURE_STEPS + 1, dtype=torch.float32) * 0.1
    start = torch.randn(b, n, 2, generator=g) * 12.0
    start[:, 0] = 0.0
    heading0 = torch.rand(b, n, generator=g) * 6.28 - 3.14
    heading0[:, 0] = 0.0
    speed = torch.rand(b, n, generator=g) * 10.0 + 1.0
    yaw_rate = (torch.rand(b, n, generator=g) - 0.5) * 0.4
    heading = heading0[..., None] + yaw_rate[..., None] * t
    vel = torch.stack((heading.cos(), heading.sin()), -1) * speed[..., None, None]
    pos = torch.cumsum(vel * 0.1, dim=2)
    pos = pos - pos[:, :, PAST_STEPS - 1 : PAST_STEPS] + start[:, :, None]
    past = torch.zeros(b, n, PAST_STEPS, NUM_AGENT_FEATURES)
    past[..., AgentFeature.X] = pos[:, :, :PAST_STEPS, 0]
    past[..., AgentFeature.Y] = pos[:, :, :PAST_STEPS, 1]
    past[..., AgentFeature.LENGTH] = 4.5
    past[..., AgentFeature.WIDTH] = 1.9
    past[..., AgentFeature.HEIGHT] = 1.6
    past[..., AgentFeature.SIN_HEADING] = heading[:, :, :PAST_STEPS].sin()
    past[..., AgentFeature.COS_HEADING] = heading[:, :, :PAST_STEPS].cos()
    past[..., AgentFeature.VX] = vel[:, :, :PAST_STEPS, 0]
    past[..., AgentFeature.VY] = vel[:, :, :PAST_STEPS, 1]
    past[..., AgentFeature.TYPE_VEHICLE] = 1.0
    past[:, 0, :, AgentFeature.IS_TARGET] = 1.0
    past[:, 1, :, AgentFeature.IS_EGO] = 1.0
    past[..., AgentFeature.TIME_OFFSET] = t[:PAST_STEPS]
    past_valid = torch.rand(b, n, PAST_STEPS, generator=g) > 0.15
    past_valid[..., -1] = True
    future = torch.cat((pos[:, :, PAST_STEPS:], vel[:, :, PAST_STEPS:]), -1)
    future_valid = torch.rand(b, n, FUTURE_STEPS, generator=g) > 0.1
    pose = torch.cat((torch.randn(b, 2, generator=g) * 10.0, torch.rand(b, 1, generator=g) * 6.0 - 3.0), -1)
    return Batch(
        agents_past=past,
        agents_past_valid=past_valid,
        agents_future=future,
        agents_future_valid=future_valid,
        agent_mask=torch.ones(b, n, dtype=torch.bool),
        agent_types=torch.zeros(b, n, dtype=torch.long),
        ego_slot=torch.ones(b, dtype=torch.long),
        future_keyframe=torch.ones(b, FUTURE_STEPS, dtype=torch.bool),
        target_to_ego=pose,
        target_world=torch.zeros(b, 3, dtype=torch.float64),
        bev_features=torch.randn(b, len(BEVClass), HW, HW, generator=g),
    )


def tiny(**decoder: object) -> ModelConfig:
    cfg = model_preset("tiny")
    return replace(cfg, decoder=replace(cfg.decoder, **decoder))  # type: ignore[arg-type]


def _layer_trajs(pred: Prediction) -> list[torch.Tensor]:
    trajs = pred.aux.layer_trajs
    assert isinstance(trajs, list)
    return trajs


# ---------- steps_per_token ----------


def test_token_shapes_with_five_steps_per_token() -> None:
    cfg = tiny(steps_per_token=SPT)
    model = BEVTraj(cfg).eval()
    assert model.decoder.time_pe.shape[0] == TOKENS
    pred = model(make_batch())
    k = cfg.num_modes
    assert pred.trajs.shape == (2, k, FUTURE_STEPS, 5)
    trajs = _layer_trajs(pred)
    assert len(trajs) == 1 + cfg.decoder.num_refine_layers
    for traj in trajs:
        assert traj.shape == (2, k, FUTURE_STEPS, 5) and bool(torch.isfinite(traj).all())
        assert bool((traj[..., 2:4] >= cfg.decoder.sigma_min).all())
    locs = pred.aux.locations
    assert locs is not None and len(locs.itr) == cfg.decoder.num_refine_layers
    for loc in locs.itr:
        assert loc.shape == (2, k, TOKENS, cfg.decoder.num_heads, cfg.decoder.num_points, 2)
    assert locs.itp.shape == (2, k, cfg.decoder.num_heads, cfg.decoder.num_points, 2)
    losses = model.loss(pred, make_batch())
    assert bool(torch.isfinite(losses["total"]))


def test_itr_references_are_previous_means_at_each_tokens_last_step() -> None:
    model = BEVTraj(tiny(steps_per_token=SPT)).eval()
    batch = make_batch()
    captured: list[torch.Tensor] = []

    def grab(module: nn.Module, args: tuple[torch.Tensor, ...]) -> None:
        captured.append(args[1].detach().clone())

    itp_refs: list[torch.Tensor] = []
    handles = [layer.deform.register_forward_pre_hook(grab) for layer in model.decoder.itr]
    handles.append(
        model.decoder.itp.deform.register_forward_pre_hook(lambda m, a: itp_refs.append(a[1].detach()))
    )
    try:
        pred = model(batch)
    finally:
        for h in handles:
            h.remove()
    trajs = _layer_trajs(pred)
    # ITP: one reference per mode, the goal in the ego frame.
    assert pred.goals is not None and len(itp_refs) == 1
    torch.testing.assert_close(itp_refs[0], se2_apply(batch.target_to_ego, pred.goals))
    assert len(captured) == len(model.decoder.itr) == 2
    b, k = pred.trajs.shape[:2]
    last_steps = list(range(SPT - 1, FUTURE_STEPS, SPT))
    assert last_steps[:3] == [4, 9, 14] and last_steps[-1] == 59 and len(last_steps) == TOKENS
    for i, ref in enumerate(captured):
        prev = trajs[i][:, :, last_steps, :2]  # stage i feeds ITR layer i
        want = se2_apply(batch.target_to_ego, prev.reshape(b, k * TOKENS, 2))
        assert ref.shape == (b, k * TOKENS, 2)
        torch.testing.assert_close(ref, want)
        # Not the first step of each token (a regression check of the slicing).
        first = se2_apply(batch.target_to_ego, trajs[i][:, :, 0::SPT, :2].reshape(b, k * TOKENS, 2))
        assert not torch.allclose(ref, first)


def test_each_token_predicts_its_own_five_steps() -> None:
    torch.manual_seed(1)
    head = GMMHead(16, FUTURE_STEPS, cls_step_dim=4, steps_per_token=SPT)
    x = torch.randn(2, 3, TOKENS, 16)
    traj, logits = head(x)
    assert traj.shape == (2, 3, FUTURE_STEPS, 5) and logits.shape == (2, 3)
    j = 4  # change token 4 only: steps 20..24 change, nothing else
    x2 = x.clone()
    x2[:, :, j] += 1.0
    traj2, _ = head(x2)
    changed = (traj2 - traj).abs().amax(dim=(0, 1, 3)) > 0  # (T,)
    want = torch.zeros(FUTURE_STEPS, dtype=torch.bool)
    want[j * SPT : (j + 1) * SPT] = True
    assert changed.tolist() == want.tolist()


def test_cumulative_head_integrates_scaled_displacements() -> None:
    torch.manual_seed(2)
    scale, sigma_min = 0.7, 0.05
    head = GMMHead(16, FUTURE_STEPS, 4, sigma_min, 0.9, scale, cumulative=True, steps_per_token=SPT)
    raw_out: list[torch.Tensor] = []
    handle = head.reg.register_forward_hook(lambda m, a, out: raw_out.append(out.detach().clone()))
    x = torch.randn(2, 3, TOKENS, 16) * 3.0
    base = torch.randn(2, 3, FUTURE_STEPS, 2)
    traj, _ = head(x)
    traj_b, _ = head(x, base=base)
    handle.remove()
    raw = raw_out[0]
    assert raw.shape == (2, 3, TOKENS, 5 * SPT)
    # Token j's 25 outputs are 5 steps x (dx, dy, sx, sy, rho): step 5j + s reads raw[..., j, 5s : 5s + 5].
    want = torch.zeros(2, 3, FUTURE_STEPS, 2)
    for j in range(TOKENS):
        for s in range(SPT):
            want[:, :, j * SPT + s] = raw[:, :, j, 5 * s : 5 * s + 2] * scale
    want = torch.cumsum(want, dim=2)
    torch.testing.assert_close(traj[..., :2], want)
    torch.testing.assert_close(traj_b[..., :2], base + want)
    assert bool((traj[..., 2:4] >= sigma_min).all()) and bool((traj[..., 4].abs() <= 0.9).all())
    sx = torch.nn.functional.softplus(raw[:, :, 2, 5 * 3 + 2]) + sigma_min  # step 13 = token 2, slot 3
    torch.testing.assert_close(traj[:, :, 13, 2], sx)


@pytest.mark.parametrize("spt", [7, 0, 120])
def test_steps_per_token_must_divide_the_horizon(spt: int) -> None:
    cfg = tiny(steps_per_token=spt)
    with pytest.raises(ValueError, match="steps_per_token"):
        validate_config(cfg)
    with pytest.raises(ValueError, match="steps_per_token"):
        resolve(cfg)
    with pytest.raises(ValueError, match="steps_per_token"):
        GMMHead(8, FUTURE_STEPS, steps_per_token=spt)


def test_dividing_steps_per_token_is_accepted() -> None:
    for spt in (1, 2, 3, 4, 5, 6, 10, 12, 15, 20, 30, 60):
        validate_config(tiny(steps_per_token=spt))


# ---------- goal anchoring ----------


def _zero_last(mlp: nn.Module) -> None:
    last = [m for m in mlp.modules() if isinstance(m, nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        assert last.bias is not None
        last.bias.zero_()


@pytest.mark.parametrize("cumulative", [False, True])
def test_anchored_itp_is_constant_acceleration_path_plus_residual(cumulative: bool) -> None:
    cfg = replace(tiny(anchor="goal", cumulative=cumulative), normalize=True)
    model = BEVTraj(cfg).eval()
    batch = make_batch(seed=3)
    velocity = batch.agents_past[:, 0, -1, [AgentFeature.VX, AgentFeature.VY]]
    raw_out: list[torch.Tensor] = []
    handle = model.decoder.itp.head.reg.register_forward_hook(
        lambda m, a, out: raw_out.append(out.detach().clone())
    )
    with torch.no_grad():
        pred = model(batch)
    handle.remove()
    assert pred.goals is not None
    path = constant_acceleration_path(pred.goals, velocity, FUTURE_STEPS, DT)
    b, k = pred.goals.shape[:2]
    raw = raw_out[0].view(b, k, FUTURE_STEPS, 5)[..., :2]
    residual = raw * (10.0 * DT) if cumulative else raw * 10.0  # normalize: units of 10 m (m/s)
    if cumulative:
        residual = residual.cumsum(dim=2)
    itp = _layer_trajs(pred)[0]
    torch.testing.assert_close(itp[..., :2] - path, residual, atol=1e-4, rtol=1e-4)

    # With the head's output zeroed the ITP means are exactly the path.
    _zero_last(model.decoder.itp.head.reg)
    with torch.no_grad():
        pred = model(batch)
    assert pred.goals is not None
    path = constant_acceleration_path(pred.goals, velocity, FUTURE_STEPS, DT)
    itp = _layer_trajs(pred)[0]
    torch.testing.assert_close(itp[..., :2], path, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(itp[:, :, -1, :2], pred.goals, atol=1e-5, rtol=1e-5)


def test_anchored_goals_are_offsets_from_constant_velocity_end() -> None:
    cfg = replace(tiny(anchor="goal"), normalize=True)
    model = BEVTraj(cfg).eval()
    batch = make_batch(seed=4)
    velocity = batch.agents_past[:, 0, -1, [AgentFeature.VX, AgentFeature.VY]]
    with torch.no_grad():
        goals_before = model(batch).goals
    _zero_last(model.decoder.sgcp.goal_head)
    with torch.no_grad():
        pred = model(batch)
    assert pred.goals is not None and goals_before is not None
    want = (velocity * (FUTURE_STEPS * DT))[:, None].expand_as(pred.goals)
    torch.testing.assert_close(pred.goals, want)
    assert not torch.allclose(goals_before, want)
    refs = pred.aux.references
    assert isinstance(refs, torch.Tensor)
    torch.testing.assert_close(refs, pred.goals)


def test_unanchored_goals_with_zeroed_head_are_zero() -> None:
    model = BEVTraj(tiny(anchor="none", goal_offset="metres")).eval()
    _zero_last(model.decoder.sgcp.goal_head)
    _zero_last(model.decoder.itp.head.reg)
    with torch.no_grad():
        pred = model(make_batch(seed=5))
    assert pred.goals is not None
    assert torch.all(pred.goals == 0)
    assert torch.all(_layer_trajs(pred)[0][..., :2] == 0)


def test_bad_anchor_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"decoder\.anchor"):
        validate_config(tiny(anchor="bogus"))
