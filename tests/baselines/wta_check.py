"""The check both winner-takes-all baselines (MLP, HD map) share: their loss is the weighted
``wta_terms`` of the least-ADE mode, and it back-propagates into every parameter."""

from __future__ import annotations

import torch
from torch import nn

from bevtraj.data.schema import Batch
from bevtraj.model.losses import best_mode, wta_terms


def assert_weighted_wta_loss(model: nn.Module, batch: Batch, reg: float, sigma: float, cls: float) -> None:
    """``model.loss`` equals ``reg`` / ``sigma`` / ``cls`` times the WTA terms, total their sum, and
    every parameter gets a finite gradient."""
    pred = model(batch)
    out = model.loss(pred, batch)
    assert set(out) == {"reg", "sigma", "cls", "total"}
    assert all(bool(torch.isfinite(v)) for v in out.values())
    gt, valid = batch.agents_future[:, 0, :, :2], batch.agents_future_valid[:, 0]
    logits = pred.aux.layer_logits
    assert isinstance(logits, list)
    terms = wta_terms(pred.trajs, logits[0], gt, valid, best_mode(pred.trajs, gt, valid))
    torch.testing.assert_close(out["reg"], reg * terms["reg"])
    torch.testing.assert_close(out["sigma"], sigma * terms["sigma"])
    torch.testing.assert_close(out["cls"], cls * terms["cls"])
    torch.testing.assert_close(out["total"], out["reg"] + out["sigma"] + out["cls"])
    out["total"].backward()
    assert all(p.grad is not None and bool(torch.isfinite(p.grad).all()) for p in model.parameters())
