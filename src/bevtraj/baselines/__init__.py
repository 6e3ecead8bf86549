"""Baseline predictors behind the :class:`bevtraj.prediction.Predictor` protocol: constant velocity,
CTRV and lane following on the HD map (no learning), and the plain MLP (trained like BEVTraj,
:mod:`bevtraj.baselines.mlp`)."""

from bevtraj.baselines.constant_velocity import DEFAULT_SIGMA_M, ConstantVelocity
from bevtraj.baselines.ctrv import CTRV
from bevtraj.baselines.lane_following import LaneFollowing
from bevtraj.baselines.mlp import MLPBaseline, MLPConfig

__all__ = ["CTRV", "DEFAULT_SIGMA_M", "ConstantVelocity", "LaneFollowing", "MLPBaseline", "MLPConfig"]
