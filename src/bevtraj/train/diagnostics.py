"""Training diagnostics: what each loss term pulls, and whether the mode scores point at the best mode.

* :func:`loss_gradient_norms`: the global gradient norm of every weighted loss term on its own (one
  backward per term, so the module computes it only every ``train.diagnostics_every_n_steps``);
* :func:`mode_agreement`: how often the most probable mode, the best mode (least ADE + FDE of the
  means) and the likelihood-posterior winner (the paper loss's soft target) coincide;
* :func:`sigma_statistics`: the spread the model claims for its best mode;
* :func:`goal_response`: how much the goal proposals move with the input, against how much the
  ground truth does (near 0: the goals are fixed offsets from the constant-velocity end point,
  the same for every target, which is what the tiny model learns first);
* :func:`modes_behind`: the share of modes that end well behind the target, guesses that a
  vehicle's future almost never needs (offsets learned for fast targets, applied to standing ones).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import torch

from bevtraj.conventions import DT
from bevtraj.data.schema import Batch
from bevtraj.model.decoder.anchor import constant_velocity_end, current_velocity
from bevtraj.model.losses import best_mode, final_position, gaussian_nll
from bevtraj.prediction import Prediction

SUMMARY_TERMS: frozenset[str] = frozenset({"total", "multi"})
"""Loss entries that are sums of other entries (skipped by :func:`loss_gradient_norms`)."""


def loss_gradient_norms(
    losses: Mapping[str, torch.Tensor], parameters: Iterable[torch.nn.Parameter]
) -> dict[str, float]:
    """Global L2 norm of the gradient of each loss term alone (the graph is kept for the real backward).

    Args:
        losses: Weighted loss terms (``bevtraj_loss`` output); sums (``total``, ``multi``) are skipped.
        parameters: The parameters the norms are taken over.

    Returns:
        ``{term: norm}``; a term that reaches no parameter (a constant, e.g. the goal loss without
        SGCP, or a graph outside ``parameters``) has norm 0.
    """
    params = [p for p in parameters if p.requires_grad]
    out: dict[str, float] = {}
    for name, value in losses.items():
        if name in SUMMARY_TERMS:
            continue
        if not value.requires_grad:
            out[name] = 0.0
            continue
        grads = torch.autograd.grad(value, params, retain_graph=True, allow_unused=True)
        squares = [g.detach().float().pow(2).sum() for g in grads if g is not None]
        out[name] = float(torch.stack(squares).sum().sqrt()) if squares else 0.0
    return out


def mode_agreement(pred: Prediction, batch: Batch) -> dict[str, float]:
    """Agreement of argmax(probability), the best mode and the posterior winner over the batch.

    Returns:
        ``prob_is_best``, ``prob_is_posterior``, ``posterior_is_best``: fractions of the targets with
        a valid future (NaN when there is none).
    """
    gt = batch.agents_future[:, 0, :, :2]
    valid = batch.agents_future_valid[:, 0]
    has = valid.any(dim=1)
    if not bool(has.any()):
        nan = float("nan")
        return {"prob_is_best": nan, "prob_is_posterior": nan, "posterior_is_best": nan}
    traj = pred.trajs.detach()
    best = best_mode(traj, gt, valid)
    gt0 = torch.where(valid[..., None], gt, torch.zeros_like(gt))
    nll = gaussian_nll(traj, gt0)
    nll = torch.where(valid[:, None, :], nll, torch.zeros_like(nll)).sum(-1)
    posterior = (torch.log(pred.probs.detach().clamp(min=1e-12)) - nll).argmax(dim=1)
    top = pred.probs.detach().argmax(dim=1)

    def share(a: torch.Tensor, b: torch.Tensor) -> float:
        return float((a == b)[has].float().mean())

    return {
        "prob_is_best": share(top, best),
        "prob_is_posterior": share(top, posterior),
        "posterior_is_best": share(posterior, best),
    }


def sigma_statistics(pred: Prediction, batch: Batch) -> dict[str, float]:
    """Median sigma (mean of x and y) of the best mode at the first and last step, and the best
    mode's probability (mean over targets with a valid future; NaN when there is none)."""
    gt = batch.agents_future[:, 0, :, :2]
    valid = batch.agents_future_valid[:, 0]
    has = valid.any(dim=1)
    if not bool(has.any()):
        nan = float("nan")
        return {"sigma_first": nan, "sigma_last": nan, "best_prob": nan}
    traj = pred.trajs.detach()
    best = best_mode(traj, gt, valid)
    rows = torch.arange(traj.shape[0], device=traj.device)
    sigma = traj[rows, best][..., 2:4].mean(-1)[has]  # (M, T)
    best_prob = pred.probs.detach()[rows, best][has]
    return {
        "sigma_first": float(sigma[:, 0].median()),
        "sigma_last": float(sigma[:, -1].median()),
        "best_prob": float(best_prob.mean()),
    }


def goal_response(pred: Prediction, batch: Batch) -> float:
    """Spread of the goals over the batch, relative to the spread of the true end points.

    Both are taken as offsets from the target's constant-velocity end point: per mode k and axis,
    the standard deviation over the targets of ``goal_k - cv_end``, averaged over modes and axes,
    divided by the mean over axes of the standard deviation of ``final - cv_end``. 0 when every
    target gets the same offsets; about 1 when the goals vary as much as the futures do.

    Returns:
        The ratio, or NaN without goals, with fewer than two targets that have a valid future, or
        when the true offsets do not vary.
    """
    if pred.goals is None:
        return float("nan")
    gt = batch.agents_future[:, 0, :, :2]
    final, has = final_position(gt, batch.agents_future_valid[:, 0])
    if int(has.sum()) < 2:
        return float("nan")
    steps = gt.shape[1]
    cv_end = constant_velocity_end(current_velocity(batch.agents_past[:, 0]), steps, DT)  # (B, 1, 2)
    goals = (pred.goals.detach() - cv_end)[has]  # (M, K, 2)
    truth = (final[:, None] - cv_end)[has, 0]  # (M, 2)
    scale = float(truth.std(dim=0).mean())
    if not scale > 0.0:
        return float("nan")
    return float(goals.std(dim=0).mean()) / scale


BEHIND_M = 5.0
"""A mode whose final mean lies more than this far behind the target (target-frame x) is behind."""


def modes_behind(pred: Prediction) -> float:
    """Share of all modes (over the batch) whose final mean has target-frame x < -``BEHIND_M``."""
    end_x = pred.trajs.detach()[:, :, -1, 0]
    return float((end_x < -BEHIND_M).float().mean())


def mode_entropy(probs: torch.Tensor) -> float:
    """Mean entropy (nats) of the mode distributions: log K when uniform, 0 when one-hot."""
    p = probs.detach().clamp(min=1e-12)
    return float(-(p * p.log()).sum(-1).mean())


__all__ = [
    "goal_response",
    "loss_gradient_norms",
    "mode_agreement",
    "mode_entropy",
    "modes_behind",
    "sigma_statistics",
]
