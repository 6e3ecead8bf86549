"""What the plain MLP and the HD-map baseline share: K modes as per-step velocities, trained
winner-takes-all (:func:`bevtraj.model.losses.wta_terms`)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from bevtraj.conventions import DT
from bevtraj.data.schema import Batch
from bevtraj.model.losses import best_mode, wta_terms
from bevtraj.model.scaling import MOTION_SCALE_M
from bevtraj.prediction import Prediction, PredictionAux, require_aux


@dataclass
class WTALossConfig:
    """The loss settings both baselines' configs share (their sections ``mlp`` and ``hdmap``).

    Attributes:
        sigma_min: Floor of the predicted sigmas (metres).
        reg_weight: Weight of the means' SmoothL1.
        sigma_weight: Weight of the sigmas' Gaussian NLL.
        cls_weight: Weight of the mode cross-entropy.
        smooth_l1_beta: SmoothL1 transition (metres).
    """

    sigma_min: float = 0.01
    reg_weight: float = 1.0
    sigma_weight: float = 0.1
    cls_weight: float = 1.0
    smooth_l1_beta: float = 1.0

    def loss_checks(self) -> tuple[tuple[str, bool], ...]:
        """(field, in range) for every loss field."""
        weights = ("reg_weight", "sigma_weight", "cls_weight")
        return (
            ("sigma_min", self.sigma_min > 0),
            *((name, getattr(self, name) >= 0) for name in weights),
            ("smooth_l1_beta", self.smooth_l1_beta > 0),
        )


def velocity_prediction(raw: torch.Tensor, logits: torch.Tensor, sigma_min: float) -> Prediction:
    """``raw`` (B, K, T, 5) per-step velocities (units of MOTION_SCALE_M per step time), sigma and rho
    pre-activations, and ``logits`` (B, K) -> :class:`Prediction` with trajs (B, K, T, 5), probs
    (B, K), aux ``layer_trajs`` / ``layer_logits`` (one layer)."""
    mu = (raw[..., :2] * (MOTION_SCALE_M * DT)).cumsum(dim=2)  # per-step velocities, integrated
    sigma = F.softplus(raw[..., 2:4]) + sigma_min
    rho = 0.9 * torch.tanh(raw[..., 4:5])
    trajs = torch.cat((mu, sigma, rho), dim=-1)
    aux = PredictionAux(layer_trajs=[trajs], layer_logits=[logits])
    return Prediction(trajs, logits.softmax(-1), None, aux)


def wta_loss(pred: Prediction, batch: Batch, cfg: WTALossConfig) -> dict[str, torch.Tensor]:
    """``reg``, ``sigma``, ``cls`` (weighted) and ``total`` of the target's winning mode."""
    gt = batch.agents_future[:, 0, :, :2]
    valid = batch.agents_future_valid[:, 0]
    logits = require_aux(None if pred.aux is None else pred.aux.layer_logits, "layer_logits")
    winner = best_mode(pred.trajs, gt, valid)
    terms = wta_terms(pred.trajs, logits[0], gt, valid, winner, cfg.smooth_l1_beta)
    out = {
        "reg": cfg.reg_weight * terms["reg"],
        "sigma": cfg.sigma_weight * terms["sigma"],
        "cls": cfg.cls_weight * terms["cls"],
    }
    out["total"] = out["reg"] + out["sigma"] + out["cls"]
    return out
