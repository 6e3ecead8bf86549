"""Goal anchoring: the path each mode's trajectory is built on (``DecoderConfig.anchor="goal"``)."""

from __future__ import annotations

import torch
from torch import nn

from bevtraj.conventions import AgentFeature
from bevtraj.nn.mlp import MLP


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


GOAL_OFFSET_DIMS: dict[str, int] = {"metres": 2, "speed": 4}
"""Outputs of SGCP's goal head per mode for each ``decoder.goal_offset``."""


def speed_scaled_offsets(
    raw: torch.Tensor, velocity: torch.Tensor, steps: int, dt: float, scale_m: float
) -> torch.Tensor:
    """Goal offsets with a part that scales with the target's speed (``goal_offset="speed"``).

    ``offset_k = r_k |v| H + a_k scale_m``: ``r_k`` is relative to the constant-velocity distance
    ``|v| H`` (a mode that stops halfway, ``r = (-0.5, 0)``, does so at every speed), ``a_k`` is in
    units of ``scale_m`` metres (what a standing target can still do: start).

    Args:
        raw: (B, K, 4) goal-head outputs ``(r_x, r_y, a_x, a_y)``.
        velocity: (B, 2) current velocity (target frame, m/s).
        steps: Future steps T.
        dt: Step length (s).
        scale_m: Metres per unit of ``a``.

    Returns:
        (B, K, 2) offsets in metres (target frame).
    """
    distance = velocity.norm(dim=-1) * (steps * dt)  # (B,)
    return raw[..., :2] * distance[:, None, None] + raw[..., 2:] * scale_m


class LearnedCenter(nn.Module):
    """A learned end point for the goals to be offsets from (``decoder.goal_center="learned"``).

    One regression per target from its history encoding and its scene feature, trained on every
    sample (``loss.center_weight``) rather than winner-takes-all, so it learns how a target's
    future depends on its past from far fewer windows than the mode heads do. The last layer starts
    at zero: at initialisation the center is the constant-velocity end point.

    Args:
        d_model: Width D of both inputs (and of the hidden layers).
        scale_m: Metres per unit of the head's output.
        steps: Future steps T.
        dt: Step length (s).
    """

    def __init__(self, d_model: int, scale_m: float, steps: int, dt: float) -> None:
        super().__init__()
        self.mlp = MLP(2 * d_model, d_model, 2, num_layers=3, activation=nn.ReLU)
        nn.init.zeros_(self.mlp.last.weight)
        nn.init.zeros_(self.mlp.last.bias)
        self.scale_m = scale_m
        self.steps = steps
        self.dt = dt

    def forward(self, history: torch.Tensor, feature: torch.Tensor, velocity: torch.Tensor) -> torch.Tensor:
        """(B, D) history encoding, (B, D) target scene feature, (B, 2) velocity -> (B, 2) end point."""
        offset = self.mlp(torch.cat((history, feature), dim=-1)) * self.scale_m
        return constant_velocity_end(velocity, self.steps, self.dt)[:, 0] + offset


def offset_origin(
    center: LearnedCenter | None,
    anchored: bool,
    history: torch.Tensor,
    feature: torch.Tensor,
    velocity: torch.Tensor,
    steps: int,
    dt: float,
) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """What the SGCP goals (or, SGCP off, the anchors) are offsets from.

    Args:
        center: The learned center, or None (``goal_center="cv"``).
        anchored: ``decoder.anchor == "goal"``.
        history: (B, D) target-history encoding.
        feature: (B, D) the target's scene feature.
        velocity: (B, 2) current velocity (target frame).
        steps: Future steps T.
        dt: Step length (s).

    Returns:
        ``(origin, learned)``: origin (B, 1, 2) to add to the offsets (the learned center detached,
        so only its own loss trains it; else the constant-velocity end point when anchored; else
        None), and the learned center (B, 2) for its loss, or None.
    """
    if center is not None:
        learned = center(history, feature, velocity)
        return learned.detach()[:, None], learned
    if anchored:
        return constant_velocity_end(velocity, steps, dt), None
    return None, None
