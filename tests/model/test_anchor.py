"""Goal anchoring: the constant-acceleration path, the constant-velocity end point, the current velocity."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bevtraj.conventions import DT, FUTURE_STEPS, NUM_AGENT_FEATURES, PAST_STEPS, AgentFeature
from bevtraj.model.decoder.anchor import (
    constant_acceleration_path,
    constant_velocity_end,
    current_velocity,
)

B, K = 3, 4


def _inputs(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    goals = torch.randn(B, K, 2, generator=g, dtype=torch.float64) * 20.0
    velocity = torch.randn(B, 2, generator=g, dtype=torch.float64) * 8.0
    return goals, velocity


def _np_path(goals: np.ndarray, velocity: np.ndarray, steps: int, dt: float) -> np.ndarray:
    """p(t) = v t + (g - v H)(t / H)^2 at t = dt .. steps dt, one point at a time."""
    horizon = steps * dt
    out = np.zeros((*goals.shape[:2], steps, 2))
    for b in range(goals.shape[0]):
        for k in range(goals.shape[1]):
            for i in range(steps):
                t = (i + 1) * dt
                out[b, k, i] = velocity[b] * t + (goals[b, k] - velocity[b] * horizon) * (t / horizon) ** 2
    return out


def test_path_matches_numpy_loop() -> None:
    goals, velocity = _inputs()
    path = constant_acceleration_path(goals, velocity, 12, 0.25)
    assert path.shape == (B, K, 12, 2) and path.dtype == torch.float64
    np.testing.assert_allclose(path.numpy(), _np_path(goals.numpy(), velocity.numpy(), 12, 0.25), rtol=1e-12)


def test_path_ends_on_goal_and_starts_at_velocity() -> None:
    goals, velocity = _inputs(1)
    path = constant_acceleration_path(goals, velocity, FUTURE_STEPS, DT)
    assert path.shape == (B, K, FUTURE_STEPS, 2)
    torch.testing.assert_close(path[:, :, -1], goals, rtol=1e-12, atol=1e-10)
    # The path starts at the origin: central difference around t = 0 via p(-dt) = -v dt + a dt^2 / 2,
    # i.e. (p(dt) - p(0)) / dt = v + a dt / 2; with a = 2 (g - v H) / H^2 that error is known exactly.
    horizon = FUTURE_STEPS * DT
    accel = 2.0 * (goals - velocity[:, None] * horizon) / horizon**2  # (B, K, 2)
    forward_diff = path[:, :, 0] / DT
    torch.testing.assert_close(forward_diff, velocity[:, None].expand_as(goals) + accel * DT / 2)
    # Second differences are the constant acceleration times dt^2 everywhere.
    second = path[:, :, 2:] - 2 * path[:, :, 1:-1] + path[:, :, :-2]
    torch.testing.assert_close(second, (accel * DT**2)[:, :, None].expand_as(second))
    # A finer step brings the start velocity to v.
    fine = constant_acceleration_path(goals, velocity, 60000, horizon / 60000)
    start_v = fine[:, :, 0] / (horizon / 60000)
    torch.testing.assert_close(start_v, velocity[:, None].expand_as(goals), atol=1e-3, rtol=0)


def test_goal_at_constant_velocity_end_gives_constant_velocity() -> None:
    _, velocity = _inputs(2)
    end = constant_velocity_end(velocity, FUTURE_STEPS, DT)  # (B, 1, 2)
    assert end.shape == (B, 1, 2)
    torch.testing.assert_close(end[:, 0], velocity * (FUTURE_STEPS * DT))
    path = constant_acceleration_path(end, velocity, FUTURE_STEPS, DT)
    t = torch.arange(1, FUTURE_STEPS + 1, dtype=torch.float64) * DT
    want = velocity[:, None, None, :] * t[None, None, :, None]
    torch.testing.assert_close(path, want, rtol=1e-12, atol=1e-12)


def test_path_follows_goal_dtype_and_velocity_dtype_is_cast() -> None:
    goals, velocity = _inputs(3)
    path = constant_acceleration_path(goals.float(), velocity, 10, 0.1)
    assert path.dtype == torch.float32
    np.testing.assert_allclose(
        path.numpy(), _np_path(goals.float().numpy(), velocity.numpy(), 10, 0.1), rtol=1e-5, atol=1e-5
    )


def test_current_velocity_reads_last_past_step() -> None:
    g = torch.Generator().manual_seed(4)
    past = torch.randn(B, PAST_STEPS, NUM_AGENT_FEATURES, generator=g)
    v = current_velocity(past)
    assert v.shape == (B, 2)
    for b in range(B):
        assert v[b, 0].item() == past[b, -1, AgentFeature.VX].item()
        assert v[b, 1].item() == past[b, -1, AgentFeature.VY].item()
    # Only the last step matters.
    changed = past.clone()
    changed[:, :-1] = 1e3
    assert torch.equal(current_velocity(changed), v)
    changed[:, -1, AgentFeature.X] = -7.0
    assert torch.equal(current_velocity(changed), v)


@pytest.mark.parametrize("steps", [1, 5, 60])
def test_path_shape_for_any_horizon(steps: int) -> None:
    goals, velocity = _inputs(5)
    path = constant_acceleration_path(goals, velocity, steps, DT)
    assert path.shape == (B, K, steps, 2)
    torch.testing.assert_close(path[:, :, -1], goals)
