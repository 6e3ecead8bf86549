"""Training diagnostics: per-term gradient norms against manual autograd, and mode agreement / sigma
statistics / mode entropy on hand-built predictions where the best, most probable and posterior modes
are known."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from bevtraj.conventions import DT, AgentFeature
from bevtraj.data.schema import Batch
from bevtraj.prediction import Prediction
from bevtraj.train.diagnostics import (
    goal_response,
    loss_gradient_norms,
    mode_agreement,
    mode_entropy,
    modes_behind,
    sigma_statistics,
)

from .standin import target_batch

T, K = 4, 3


# ---------- loss_gradient_norms ----------


def _model_and_losses() -> tuple[nn.Module, dict[str, torch.Tensor]]:
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 2))
    x = torch.randn(5, 3)
    y = model(x)
    a = 2.0 * y[:, 0].pow(2).mean()
    b = (y[:, 1] - 1.0).abs().mean()
    return model, {"a": a, "b": b, "multi": a + b, "total": 3.0 * a + b}


def _manual_norm(term: torch.Tensor, params: list[nn.Parameter]) -> float:
    grads = torch.autograd.grad(term, params, retain_graph=True)
    return math.sqrt(sum(float((g.double() ** 2).sum()) for g in grads))


def test_gradient_norms_match_manual_autograd_and_skip_sums() -> None:
    model, losses = _model_and_losses()
    params = list(model.parameters())
    want = {name: _manual_norm(losses[name], params) for name in ("a", "b")}
    got = loss_gradient_norms(losses, model.parameters())
    assert set(got) == {"a", "b"}
    for name, value in want.items():
        assert got[name] == pytest.approx(value, rel=1e-6), name
    assert got["a"] > 0 and got["b"] > 0 and got["a"] != pytest.approx(got["b"])
    # No gradient was accumulated, and the graph still backs the real backward.
    assert all(p.grad is None for p in params)
    losses["total"].backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in params)


def test_gradient_norms_over_a_parameter_subset() -> None:
    model, losses = _model_and_losses()
    last = list(model[2].parameters())
    got = loss_gradient_norms(losses, last)
    for name in ("a", "b"):
        assert got[name] == pytest.approx(_manual_norm(losses[name], last), rel=1e-6)
    # A term that reaches none of the given parameters has norm 0.
    only_first = {"c": model[0].weight.sum()}
    assert loss_gradient_norms(only_first, last) == {"c": 0.0}


def test_frozen_parameters_are_left_out() -> None:
    model, losses = _model_and_losses()
    model[0].requires_grad_(False)  # after the forward: the graph still reaches it
    got = loss_gradient_norms(losses, model.parameters())
    trainable = [p for p in model.parameters() if p.requires_grad]
    assert len(trainable) == 2
    for name in ("a", "b"):
        assert got[name] == pytest.approx(_manual_norm(losses[name], trainable), rel=1e-6)


# ---------- mode_agreement / sigma_statistics ----------


def _known_case() -> tuple[Prediction, Batch, dict[str, list[int]]]:
    """Four targets (the last without a valid future) with designed best / top / posterior modes.

    * sample 0: mode 0 exact with a small sigma: best = top = posterior = 0;
    * sample 1: mode 0 exact but sigma 20; mode 1 1 m off with sigma 1 and the highest probability:
      best 0, top 1, posterior 1;
    * sample 2: mode 2 exact with a small sigma, mode 0 most probable (0.5) but 6 m off:
      best 2, top 0, posterior 2.
    """
    t = torch.arange(1, T + 1, dtype=torch.float32)
    gt = torch.stack((t, 0.5 * t), -1).expand(4, T, 2).clone()
    valid = torch.ones(4, T, dtype=torch.bool)
    valid[1, 2] = False
    valid[3] = False
    mu = gt[:, None].repeat(1, K, 1, 1) + 30.0  # far by default
    sigma = torch.full((4, K, T, 2), 2.0)
    rho = torch.zeros(4, K, T, 1)
    mu[0, 0] = gt[0]
    sigma[0, 0] = 0.3
    mu[1, 0] = gt[1]
    sigma[1, 0] = 20.0
    mu[1, 1] = gt[1] + torch.tensor([1.0, 0.0])
    sigma[1, 1] = 1.0
    mu[2, 2] = gt[2]
    sigma[2, 2] = 0.5
    mu[2, 0] = gt[2] + torch.tensor([0.0, 6.0])
    sigma[2, 0] = torch.tensor([0.5, 0.8])
    sigma[:, :, -1] *= 1.5  # the last step is wider
    traj = torch.cat((mu, sigma, rho), -1)
    probs = torch.tensor(
        [[0.6, 0.3, 0.1], [0.2, 0.7, 0.1], [0.5, 0.2, 0.3], [0.1, 0.1, 0.8]], dtype=torch.float32
    )
    design = {"best": [0, 0, 2], "top": [0, 1, 0], "posterior": [0, 1, 2]}
    return Prediction(traj, probs, None), target_batch(gt, valid), design


def _reference_posterior(pred: Prediction, batch: Batch) -> list[int]:
    gt = batch.agents_future[:, 0, :, :2]
    valid = batch.agents_future_valid[:, 0]
    out = []
    for b in range(3):
        scores = []
        for k in range(K):
            steps = pred.trajs[b, k][valid[b]]
            cov = torch.diag_embed(steps[:, 2:4] ** 2)
            mvn = torch.distributions.MultivariateNormal(steps[:, :2], covariance_matrix=cov)
            scores.append(math.log(pred.probs[b, k]) + float(mvn.log_prob(gt[b][valid[b]]).sum()))
        out.append(int(np.argmax(scores)))
    return out


def test_mode_agreement_on_designed_case() -> None:
    pred, batch, design = _known_case()
    assert _reference_posterior(pred, batch) == design["posterior"]
    got = mode_agreement(pred, batch)

    def share(a: list[int], b: list[int]) -> float:
        return float(np.mean([x == y for x, y in zip(a, b, strict=True)]))

    assert got["prob_is_best"] == pytest.approx(share(design["top"], design["best"]))  # 1/3
    assert got["prob_is_posterior"] == pytest.approx(share(design["top"], design["posterior"]))  # 2/3
    assert got["posterior_is_best"] == pytest.approx(share(design["posterior"], design["best"]))  # 2/3
    assert got["prob_is_best"] == pytest.approx(1 / 3)


def test_sigma_statistics_on_designed_case() -> None:
    pred, batch, design = _known_case()
    got = sigma_statistics(pred, batch)
    rows = [pred.trajs[b, design["best"][b]] for b in range(3)]
    first = [float(r[0, 2:4].mean()) for r in rows]  # 0.3, 20, 0.5
    last = [float(r[-1, 2:4].mean()) for r in rows]
    assert got["sigma_first"] == pytest.approx(float(np.median(first)))
    assert got["sigma_first"] == pytest.approx(0.5)
    assert got["sigma_last"] == pytest.approx(float(np.median(last)))
    assert got["sigma_last"] == pytest.approx(0.75)
    want_prob = np.mean([float(pred.probs[b, design["best"][b]]) for b in range(3)])  # (0.6 + 0.2 + 0.3) / 3
    assert got["best_prob"] == pytest.approx(want_prob)


def test_targets_without_future_are_ignored_and_all_invalid_is_nan() -> None:
    pred, batch, _ = _known_case()
    base = {**mode_agreement(pred, batch), **sigma_statistics(pred, batch)}
    # Sample 3 has no valid future: changing its prediction changes nothing.
    other = Prediction(pred.trajs.clone(), pred.probs.clone(), None)
    other.trajs[3, :, :, 2:4] = 99.0
    other.probs[3] = torch.tensor([1.0, 0.0, 0.0])
    assert {**mode_agreement(other, batch), **sigma_statistics(other, batch)} == base
    batch.agents_future_valid[:, 0] = False
    for value in (*mode_agreement(pred, batch).values(), *sigma_statistics(pred, batch).values()):
        assert math.isnan(value)


def test_mode_entropy_bounds() -> None:
    assert mode_entropy(torch.full((4, 6), 1 / 6)) == pytest.approx(math.log(6))
    assert mode_entropy(torch.eye(3)) == pytest.approx(0.0, abs=1e-9)
    p = torch.tensor([[0.5, 0.25, 0.25], [1.0, 0.0, 0.0]])
    want = (-(0.5 * math.log(0.5) + 2 * 0.25 * math.log(0.25)) + 0.0) / 2
    assert mode_entropy(p) == pytest.approx(want)


# ---------- goal_response ----------


def _goal_batch(seed: int = 0) -> tuple[Batch, torch.Tensor, torch.Tensor]:
    """Targets with random end points and velocities; returns (batch, final (B, 2), cv_end (B, 2))."""
    g = torch.Generator().manual_seed(seed)
    b = 6
    gt = torch.randn(b, T, 2, generator=g) * 5.0
    batch = target_batch(gt, torch.ones(b, T, dtype=torch.bool))
    vel = torch.randn(b, 2, generator=g) * 3.0
    batch.agents_past[:, 0, -1, int(AgentFeature.VX)] = vel[:, 0]
    batch.agents_past[:, 0, -1, int(AgentFeature.VY)] = vel[:, 1]
    return batch, gt[:, -1], vel * (T * DT)


def _goal_pred(goals: torch.Tensor | None) -> Prediction:
    b = 6
    return Prediction(trajs=torch.zeros(b, K, T, 5), probs=torch.full((b, K), 1.0 / K), goals=goals)


def test_goal_response_is_zero_for_fixed_offsets_and_one_for_the_truth() -> None:
    batch, final, cv_end = _goal_batch()
    offsets = torch.tensor([[1.0, 0.0], [-4.0, 2.0], [0.0, 7.0]])
    fixed = cv_end[:, None] + offsets[None]
    assert goal_response(_goal_pred(fixed), batch) == pytest.approx(0.0, abs=1e-6)
    truth = final[:, None].expand(-1, K, 2)
    assert goal_response(_goal_pred(truth), batch) == pytest.approx(1.0, rel=1e-6)
    half = cv_end[:, None] + 0.5 * (final - cv_end)[:, None] + offsets[None]
    assert goal_response(_goal_pred(half), batch) == pytest.approx(0.5, rel=1e-6)


def test_goal_response_matches_numpy_and_skips_targets_without_future() -> None:
    batch, final, cv_end = _goal_batch(seed=3)
    batch.agents_future_valid[4, 0] = False  # no future: left out of both spreads
    goals = torch.randn(6, K, 2, generator=torch.Generator().manual_seed(5)) * 4.0
    keep = [0, 1, 2, 3, 5]
    off = (goals - cv_end[:, None]).numpy()[keep]
    truth = (final - cv_end).numpy()[keep]
    want = off.std(axis=0, ddof=1).mean() / truth.std(axis=0, ddof=1).mean()
    assert goal_response(_goal_pred(goals), batch) == pytest.approx(float(want), rel=1e-5)


def test_goal_response_nan_without_goals_or_with_one_target() -> None:
    batch, final, _ = _goal_batch()
    assert math.isnan(goal_response(_goal_pred(None), batch))
    batch.agents_future_valid[1:, 0] = False
    assert math.isnan(goal_response(_goal_pred(final[:, None].expand(-1, K, 2)), batch))


# ---------- modes_behind ----------


def test_modes_behind_counts_final_means_more_than_5_m_behind() -> None:
    trajs = torch.zeros(2, K, T, 5)
    trajs[0, 0, -1, 0] = -5.5  # behind
    trajs[0, 1, -1, 0] = -4.9  # within the margin
    trajs[1, 2, -1, 0] = -40.0  # behind
    trajs[1, 1, 1, 0] = -40.0  # behind only midway: its end is what counts
    pred = Prediction(trajs=trajs, probs=torch.full((2, K), 1.0 / K))
    assert modes_behind(pred) == pytest.approx(2 / (2 * K))
