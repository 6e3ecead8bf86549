"""Which mode a learned predictor reports as its most probable one (``model.top_mode``).

Every metric ranks modes by probability, so minFDE1 scores the mode with the highest probability.
A classifier trained toward the winning mode estimates, per mode, the chance that it is the
closest one; its argmax is not the single guess with the least expected error. Under the
predicted mixture, the expected final displacement of reporting mode k is

    risk_k = sum_j p_j * ||end_k - end_j||,

and the mode of least risk (the mixture's medoid, a minimum-Bayes-risk choice) is the best single
guess the K modes offer. With ``"expected_fde"`` that mode takes the highest probability: its
probability and the argmax's are exchanged, so the set of probability values (their calibration,
entropy and the order of every other mode) is unchanged and minFDE_K for K = all modes cannot move.
``"probability"`` (the paper) keeps the probabilities as the classifier gave them. Models apply
the rule in eval mode only (validation, inference, export); training never sees it. Measured in
docs/training.md ("The most probable mode").
"""

from __future__ import annotations

from dataclasses import replace
from typing import Final

import torch

from bevtraj.prediction import Prediction

TOP_MODES: Final[tuple[str, ...]] = ("probability", "expected_fde")
"""``model.top_mode`` values."""


def check_top_mode(value: str) -> str:
    """``value`` when it is one of :data:`TOP_MODES`, else a ValueError naming ``model.top_mode``."""
    if value not in TOP_MODES:
        raise ValueError(f"ModelConfig.top_mode must be one of {TOP_MODES}, got {value!r}")
    return value


def least_risk_mode(ends: torch.Tensor, probs: torch.Tensor) -> torch.Tensor:
    """(B,) index of each row's mode of least expected final displacement under the mixture.

    Args:
        ends: (B, K, 2) end points of the modes.
        probs: (B, K) mode probabilities.
    """
    diff = ends[:, :, None, :] - ends[:, None, :, :]  # (B, K, K, 2)
    distance = diff.square().sum(-1).sqrt()  # no cdist: it has no ONNX export
    risk = (distance * probs[:, None, :]).sum(-1)
    return risk.argmin(dim=1)


def rank_top_mode(trajs: torch.Tensor, probs: torch.Tensor, rule: str) -> torch.Tensor:
    """The probabilities with the top mode of ``rule`` carrying the highest one.

    Args:
        trajs: (B, K, T, >=2) predicted means (x, y first).
        probs: (B, K) mode probabilities.
        rule: One of :data:`TOP_MODES` (see the module docstring).

    Returns:
        (B, K) probabilities: ``probs`` itself for ``"probability"`` or K = 1; for
        ``"expected_fde"`` the argmax's and the least-risk mode's values exchanged per row.
    """
    check_top_mode(rule)
    if rule == "probability" or probs.shape[1] == 1:
        return probs
    chosen = least_risk_mode(trajs[:, :, -1, :2], probs).unsqueeze(1)
    top = probs.argmax(dim=1, keepdim=True)
    p_top, p_chosen = probs.gather(1, top), probs.gather(1, chosen)
    return probs.scatter(1, top, p_chosen).scatter(1, chosen, p_top)


def with_top_mode(pred: Prediction, rule: str) -> Prediction:
    """``pred`` with its probabilities re-ranked by :func:`rank_top_mode` (all else kept)."""
    probs = rank_top_mode(pred.trajs, pred.probs, rule)
    return pred if probs is pred.probs else replace(pred, probs=probs)
