"""Goal anchoring: the path each mode's trajectory is built on (``DecoderConfig.anchor="goal"``)."""

from __future__ import annotations

import torch

from bevtraj.conventions import AgentFeature


def current_velocity(target_past: torch.Tensor) -> torch.Tensor:
    """(B, t, F) target rows of ``agents_past`` -> (B, 2) target-frame velocity at "now"."""
    return target_past[:, -1, [int(AgentFeature.VX), int(AgentFeature.VY)]]


def constant_acceleration_path(
    goals: torch.Tensor, velocity: torch.Tensor, steps: int, dt: float
) -> torch.Tensor:
    """The constant-acceleration path from the origin at ``velocity`` that ends on each goal.

    ``p(t) = v t + (g - v H) (t / H)^2`` with ``H = steps * dt``: ``p(0) = 0``, ``p'(0) = v`` and
    ``p(H) = g``. A goal at the constant-velocity end point ``v H`` gives constant velocity.

    Args:
        goals: (B, K, 2) end points (target frame, metres).
        velocity: (B, 2) current velocity (target frame, m/s).
        steps: Future steps T.
        dt: Step length (s).

    Returns:
        (B, K, T, 2) positions at t = dt ... T dt.
    """
    t = torch.arange(1, steps + 1, device=goals.device, dtype=goals.dtype) * dt  # (T,)
    horizon = steps * dt
    v = velocity.to(goals.dtype)[:, None, None, :]  # (B, 1, 1, 2)
    frac = (t / horizon)[:, None] ** 2  # (T, 1)
    return v * t[:, None] + (goals[:, :, None, :] - v * horizon) * frac


def constant_velocity_end(velocity: torch.Tensor, steps: int, dt: float) -> torch.Tensor:
    """(B, 2) velocity -> (B, 1, 2) the constant-velocity position after ``steps * dt`` seconds."""
    return (velocity * (steps * dt))[:, None, :]
