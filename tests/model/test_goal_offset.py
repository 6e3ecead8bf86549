"""``decoder.goal_offset="speed"``: goal offsets with a part relative to the constant-velocity
distance, wired into SGCP, and refused where there are no SGCP goals from an anchor."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from test_bevtraj import make_batch, tiny

from bevtraj.conventions import DT, FUTURE_STEPS
from bevtraj.model.bevtraj import BEVTraj
from bevtraj.model.config import ModelConfig, resolve
from bevtraj.model.decoder.anchor import constant_velocity_end, current_velocity, speed_scaled_offsets


def _speed(**kw: object) -> ModelConfig:
    cfg = tiny(**kw)
    return replace(cfg, decoder=replace(cfg.decoder, goal_offset="speed"))


def test_speed_scaled_offsets_match_a_loop() -> None:
    g = torch.Generator().manual_seed(0)
    raw = torch.randn(3, 4, 4, generator=g, dtype=torch.float64)
    velocity = torch.randn(3, 2, generator=g, dtype=torch.float64) * 6.0
    got = speed_scaled_offsets(raw, velocity, 12, 0.5, 10.0)
    want = np.zeros((3, 4, 2))
    for b in range(3):
        distance = float(np.hypot(*velocity[b].numpy())) * 12 * 0.5
        for k in range(4):
            r, a = raw[b, k, :2].numpy(), raw[b, k, 2:].numpy()
            want[b, k] = r * distance + a * 10.0
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-12)


def test_relative_part_scales_with_speed_and_vanishes_at_standstill() -> None:
    # One mode "stop halfway" (r = (-0.5, 0), a = 0) at three speeds, and one "start" (a only).
    raw = torch.tensor([[[-0.5, 0.0, 0.0, 0.0], [0.0, 0.0, 1.5, 0.0]]], dtype=torch.float64).expand(3, -1, -1)
    velocity = torch.tensor([[0.0, 0.0], [4.0, 0.0], [0.0, -8.0]], dtype=torch.float64)
    off = speed_scaled_offsets(raw, velocity, FUTURE_STEPS, DT, 10.0)
    horizon = FUTURE_STEPS * DT
    # The stop mode's goal, from the constant-velocity end point: half the distance back along x.
    torch.testing.assert_close(off[:, 0, 0], torch.tensor([0.0, -2.0, -4.0], dtype=torch.float64) * horizon)
    torch.testing.assert_close(off[0, 0], torch.zeros(2, dtype=torch.float64))  # standing: nowhere behind
    torch.testing.assert_close(off[:, 1], torch.tensor([[15.0, 0.0]] * 3, dtype=torch.float64))


@pytest.mark.parametrize("use_bev", [True, False])
def test_sgcp_goals_are_the_origin_plus_speed_scaled_head_outputs(use_bev: bool) -> None:
    torch.manual_seed(0)
    model = BEVTraj(_speed(use_bev=use_bev)).eval()
    sgcp = model.decoder.sgcp
    raw: list[torch.Tensor] = []
    sgcp.goal_head.register_forward_hook(lambda _m, _i, out: raw.append(out))
    batch = make_batch(b=3)
    with torch.no_grad():
        pred = model(batch)
    assert pred.goals is not None and raw[0].shape == (3, model.cfg.num_modes, 4)
    velocity = current_velocity(batch.agents_past[:, 0])
    want = constant_velocity_end(velocity, FUTURE_STEPS, DT) + speed_scaled_offsets(
        raw[0], velocity, FUTURE_STEPS, DT, sgcp.goal_scale
    )
    torch.testing.assert_close(pred.goals, want)


def test_speed_offsets_without_sgcp_goals_from_an_anchor_are_refused() -> None:
    cfg = _speed()
    with pytest.raises(ValueError, match=r"decoder\.goal_offset"):
        resolve(replace(cfg, decoder=replace(cfg.decoder, anchor="none")))
    with pytest.raises(ValueError, match=r"decoder\.goal_offset"):
        resolve(replace(cfg, sgcp=False))
    with pytest.raises(ValueError, match=r"decoder\.goal_offset"):
        resolve(replace(cfg, decoder=replace(cfg.decoder, goal_offset="feet")))
