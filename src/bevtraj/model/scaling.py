"""Units the networks see: metres and metres per second in tens (``MOTION_SCALE_M``).

Positions reach +-50 m and speeds 15 m/s, while every layer is initialised for inputs and outputs of
order one. With ``ModelConfig.normalize`` on, agent features enter the Pre-Encoder divided by
:func:`agent_feature_scale`, and the position heads (dense future, goals, trajectories) predict in
units of ``MOTION_SCALE_M``; with it off (the paper's release) they read and write raw metres.
"""

from __future__ import annotations

from typing import Final

import torch

from bevtraj.conventions import NUM_AGENT_FEATURES, AgentFeature

MOTION_SCALE_M: Final[float] = 10.0
"""Metres (and metres per second) mapped to one network unit."""
SIZE_SCALE_M: Final[float] = 5.0
"""Box sizes are divided by this (a car is about 1 unit long)."""

_MOTION_COLUMNS: Final = (AgentFeature.X, AgentFeature.Y, AgentFeature.VX, AgentFeature.VY)
_SIZE_COLUMNS: Final = (AgentFeature.LENGTH, AgentFeature.WIDTH, AgentFeature.HEIGHT)


def agent_feature_scale(num_features: int = NUM_AGENT_FEATURES) -> torch.Tensor:
    """(F,) multipliers that bring the ``AgentFeature`` columns to order one (others stay 1)."""
    scale = torch.ones(num_features)
    for column in _MOTION_COLUMNS:
        if column < num_features:
            scale[column] = 1.0 / MOTION_SCALE_M
    for column in _SIZE_COLUMNS:
        if column < num_features:
            scale[column] = 1.0 / SIZE_SCALE_M
    return scale


def output_scale(normalize: bool) -> float:
    """Metres per unit of a position head's raw output."""
    return MOTION_SCALE_M if normalize else 1.0
