"""BEVTraj training losses (paper Sec. III-C): goal, displacement, dense future and multimodal.

Conventions shared by every term:
  * the ground truth of the target is ``batch.agents_future[:, 0]`` (target frame) with the mask
    ``batch.agents_future_valid[:, 0]``; the "final GT position" is the last VALID future step;
  * masked GT steps and padded agents never contribute (``torch.where``, so even NaN there is harmless);
  * samples without any valid future step contribute nothing; every mean divides by the number of
    valid items (clamped to >= 1, so an all-invalid batch gives exact zeros).

Multimodal loss, ``LossConfig.recipe="paper"`` (AutoBots-style, per decoder layer, averaged over ITP
+ every ITR layer):
  * per-step likelihood: bivariate Gaussian N(mu, Sigma) with Sigma from (sigma_x, sigma_y, rho).
    The authors trained a Laplace on (mu, sigma) and ignored rho; we use the Gaussian because the
    model outputs rho, the entropy term is the Gaussian's, and the evaluation reads the trajectories
    as Gaussians, so the likelihood, entropy and outputs describe one distribution;
  * posterior over modes: ``p(k | gt) ∝ prior_k · prod_t N_k,t`` from the DETACHED prior (softmax of
    the logits) and the detached trajectory likelihood over the valid steps;
  * nll = Σ_k post_k · Σ_t nll_k,t / (valid steps in the batch);
  * kl = KL(post ‖ prior) per valid sample (gradient flows into the prior only);
  * entropy = per valid sample, the largest over modes of that mode's mean per-step entropy (mean over
    valid steps, so it does not scale with the horizon);
  * aux = per valid sample, min over modes of (ADE + FDE) of the means (ADE over valid steps, FDE at
    the last valid step).

``recipe="wta"``: winner-takes-all (see :func:`wta_terms`); with ``shared_winner`` the winner is
picked once on the final layer and trains every layer and the goal of the same mode, so mode k is
one hypothesis from its goal to its refined trajectory.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from bevtraj.data.schema import Batch
from bevtraj.prediction import Prediction, PredictionAux, require_aux

if TYPE_CHECKING:
    from bevtraj.model.config import LossConfig

_LOG_2PI = math.log(2.0 * math.pi)


def _safe_count(x: torch.Tensor) -> torch.Tensor:
    return x.sum().to(torch.float32).clamp(min=1.0)


def final_position(future_xy: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Position at the last valid future step.

    Args:
        future_xy: (B, T, 2) ground-truth positions.
        valid: (B, T) bool.

    Returns:
        ``(final (B, 2), has_future (B,) bool)``; rows without a valid step hold zeros.
    """
    t = valid.shape[1]
    steps = torch.arange(t, device=valid.device).expand_as(valid)
    last = torch.where(valid, steps, torch.full_like(steps, -1)).max(dim=1).values  # (B,)
    has = last >= 0
    idx = last.clamp(min=0)
    final = future_xy.gather(1, idx.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(1)
    return torch.where(has[:, None], final, torch.zeros_like(final)), has


def goal_loss(
    goals: torch.Tensor,
    final: torch.Tensor,
    has: torch.Tensor,
    form: str = "squared",
    index: torch.Tensor | None = None,
    beta: float = 1.0,
    relax: float = 0.0,
) -> torch.Tensor:
    """Goal regression of the winning goal per sample (relaxed: every goal), mean over valid samples.

    Args:
        goals: (B, K, 2) predicted goals.
        final: (B, 2) final GT position.
        has: (B,) bool, sample has a valid future.
        form: ``"squared"`` (paper: squared L2) or ``"smooth_l1"`` (SmoothL1 per coordinate, summed).
        index: (B,) the goal to train per sample, or None for the one nearest to ``final`` (paper).
        beta: SmoothL1 transition (metres).
        relax: Relaxed winner-takes-all: the winner's error weighs ``1 - relax`` and each other
            goal's ``relax / (K - 1)`` (``LossConfig.goal_relax``; 0: the winner only).
    """
    if index is None:
        index = (goals.detach() - final[:, None]).norm(dim=-1).argmin(dim=1)
    k = goals.shape[1]
    winner_only = relax == 0.0 or k == 1
    if winner_only:
        goals = goals[torch.arange(goals.shape[0], device=goals.device), index][:, None]  # (B, 1, 2)
    if form == "squared":
        err = ((goals - final[:, None]) ** 2).sum(-1)  # (B, K) or (B, 1)
    else:
        err = F.smooth_l1_loss(goals, final[:, None].expand_as(goals), reduction="none", beta=beta).sum(-1)
    if winner_only:
        per = err[:, 0]
    else:
        win = F.one_hot(index, k).to(err.dtype)
        per = (((1.0 - relax) * win + relax / (k - 1) * (1.0 - win)) * err).sum(-1)
    return torch.where(has, per, torch.zeros_like(per)).sum() / _safe_count(has)


def displacement_loss(
    fde_pred: torch.Tensor, goals: torch.Tensor, final: torch.Tensor, has: torch.Tensor, beta: float = 1.0
) -> torch.Tensor:
    """SmoothL1 of each goal's predicted FDE against its real FDE, mean over K and valid samples.

    The real FDE ``‖goal_k − g‖`` is computed from detached goals: the FDE head learns to predict the
    error of its goal, it does not move the goal.

    Args:
        fde_pred: (B, K) predicted final displacement errors.
        goals: (B, K, 2) predicted goals.
        final: (B, 2) final GT position.
        has: (B,) bool.
        beta: SmoothL1 transition point (metres).
    """
    real = (goals.detach() - final[:, None]).norm(dim=-1)
    per = F.smooth_l1_loss(fde_pred, real, reduction="none", beta=beta).mean(dim=1)
    return torch.where(has, per, torch.zeros_like(per)).sum() / _safe_count(has)


def dense_loss(dense: torch.Tensor, future: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Masked L1 of the dense future of every valid agent and step.

    Args:
        dense: (B, N, T, 4) predicted x, y, vx, vy (target frame).
        future: (B, N, T, 4) ground truth.
        valid: (B, N, T) bool = agent_mask & agents_future_valid.

    Returns:
        Σ over valid (b, n, t) of the L1 norm of the 4-vector error, divided by the valid count.
    """
    err = (dense - future).abs().sum(-1)
    return torch.where(valid, err, torch.zeros_like(err)).sum() / _safe_count(valid)


def gaussian_nll(traj: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Per-step negative log-likelihood of a bivariate Gaussian.

    Args:
        traj: (B, K, T, 5) mu_x, mu_y, sigma_x, sigma_y, rho.
        gt: (B, T, 2) ground truth.

    Returns:
        (B, K, T) ``-log N(gt; mu, Sigma)``.
    """
    dx = gt[:, None, :, 0] - traj[..., 0]
    dy = gt[:, None, :, 1] - traj[..., 1]
    sx, sy, rho = traj[..., 2], traj[..., 3], traj[..., 4]
    one_m = 1.0 - rho**2
    z = (dx / sx) ** 2 + (dy / sy) ** 2 - 2.0 * rho * dx * dy / (sx * sy)
    return _LOG_2PI + torch.log(sx) + torch.log(sy) + 0.5 * torch.log(one_m) + z / (2.0 * one_m)


def gaussian_entropy(traj: torch.Tensor) -> torch.Tensor:
    """Differential entropy of each step's bivariate Gaussian: (B, K, T) ``log(2πe σx σy sqrt(1−ρ²))``."""
    sx, sy, rho = traj[..., 2], traj[..., 3], traj[..., 4]
    return 1.0 + _LOG_2PI + torch.log(sx) + torch.log(sy) + 0.5 * torch.log(1.0 - rho**2)


def multimodal_terms(
    traj: torch.Tensor,
    logits: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor,
    mode_target: str = "posterior",
) -> dict[str, torch.Tensor]:
    """Unweighted AutoBots-style terms of one decoder layer (see the module docstring).

    Args:
        traj: (B, K, T, 5) predicted GMM per step.
        logits: (B, K) mode logits.
        gt: (B, T, 2) target GT positions.
        valid: (B, T) bool.
        mode_target: What the ``kl`` term pulls the mode probabilities toward: ``"posterior"``
            (paper: KL(posterior ‖ prior)) or ``"best"`` (cross-entropy toward the mode with the
            least ADE + FDE, the mode the metrics reward).

    Returns:
        Dict with scalar ``nll``, ``kl``, ``entropy`` and ``aux``.
    """
    vk = valid[:, None, :]  # (B, 1, T)
    has = valid.any(dim=1)  # (B,)
    n_samples = _safe_count(has)

    nll_steps = gaussian_nll(traj, torch.where(valid[..., None], gt, torch.zeros_like(gt)))
    nll_steps = torch.where(vk, nll_steps, torch.zeros_like(nll_steps))
    nll_traj = nll_steps.sum(-1)  # (B, K)

    log_prior = F.log_softmax(logits, dim=-1)
    with torch.no_grad():
        log_post = F.log_softmax(log_prior.detach() - nll_traj.detach(), dim=-1)
        post = log_post.exp()
    nll = (post * nll_traj).sum(-1)
    nll = torch.where(has, nll, torch.zeros_like(nll)).sum() / _safe_count(valid)

    if mode_target == "best":
        kl = F.cross_entropy(logits, best_mode(traj, gt, valid), reduction="none")
    else:
        kl = (post * (log_post - log_prior)).sum(-1)
    kl = torch.where(has, kl, torch.zeros_like(kl)).sum() / n_samples

    steps = valid.sum(-1).to(traj.dtype).clamp(min=1.0)  # (B,)
    ent_steps = gaussian_entropy(traj)
    ent = torch.where(vk, ent_steps, torch.zeros_like(ent_steps)).sum(-1) / steps[:, None]
    ent = ent.max(dim=1).values
    entropy = torch.where(has, ent, torch.zeros_like(ent)).sum() / n_samples

    ade, fde = mode_errors(traj[..., :2], gt, valid)
    best = (ade + fde).min(dim=1).values
    aux = torch.where(has, best, torch.zeros_like(best)).sum() / n_samples
    return {"nll": nll, "kl": kl, "entropy": entropy, "aux": aux}


def mode_errors(
    means: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """ADE (over valid steps) and FDE (at the last valid step) of every mode's means.

    Args:
        means: (B, K, T, 2) predicted positions.
        gt: (B, T, 2) ground truth.
        valid: (B, T) bool.

    Returns:
        ``(ade, fde)``, each (B, K); zero for samples without a valid step.
    """
    vk = valid[:, None, :]
    steps = valid.sum(-1).to(means.dtype).clamp(min=1.0)
    final, _ = final_position(gt, valid)
    dist = (means - torch.where(valid[..., None], gt, torch.zeros_like(gt))[:, None]).norm(dim=-1)
    ade = torch.where(vk, dist, torch.zeros_like(dist)).sum(-1) / steps[:, None]
    t = valid.shape[1]
    step_idx = torch.arange(t, device=valid.device).expand_as(valid)
    last = torch.where(valid, step_idx, torch.full_like(step_idx, -1)).max(dim=1).values.clamp(min=0)
    mu_last = means.gather(2, last.view(-1, 1, 1, 1).expand(-1, means.shape[1], 1, 2)).squeeze(2)
    fde = (mu_last - final[:, None]).norm(dim=-1)
    has = valid.any(dim=1)[:, None]
    return torch.where(has, ade, torch.zeros_like(ade)), torch.where(has, fde, torch.zeros_like(fde))


def best_mode(traj: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """(B,) index of the mode whose means have the least ADE + FDE (ties: lowest index)."""
    ade, fde = mode_errors(traj[..., :2].detach(), gt, valid)
    return (ade + fde).argmin(dim=1)


def wta_terms(
    traj: torch.Tensor,
    logits: torch.Tensor,
    gt: torch.Tensor,
    valid: torch.Tensor,
    winner: torch.Tensor,
    beta: float = 1.0,
) -> dict[str, torch.Tensor]:
    """Unweighted winner-takes-all terms of one decoder layer.

    * reg: SmoothL1 of the winner's means (per coordinate, summed over x, y), mean over valid steps;
    * sigma: the winner's per-step Gaussian NLL with its means detached (trains sigma and rho only),
      mean over valid steps;
    * cls: cross-entropy of the logits toward the winner, mean over valid samples.

    Args:
        traj: (B, K, T, 5) predicted GMM per step.
        logits: (B, K) mode logits.
        gt: (B, T, 2) target GT positions.
        valid: (B, T) bool.
        winner: (B,) the winning mode of each sample.
        beta: SmoothL1 transition (metres).
    """
    has = valid.any(dim=1)
    gt0 = torch.where(valid[..., None], gt, torch.zeros_like(gt))
    win = traj[torch.arange(traj.shape[0], device=traj.device), winner]  # (B, T, 5)
    reg = F.smooth_l1_loss(win[..., :2], gt0, reduction="none", beta=beta).sum(-1)
    reg = torch.where(valid, reg, torch.zeros_like(reg)).sum() / _safe_count(valid)
    spread = torch.cat((win[..., :2].detach(), win[..., 2:]), dim=-1)
    nll = gaussian_nll(spread[:, None], gt0)[:, 0]
    sigma = torch.where(valid, nll, torch.zeros_like(nll)).sum() / _safe_count(valid)
    ce = F.cross_entropy(logits, winner, reduction="none")
    cls = torch.where(has, ce, torch.zeros_like(ce)).sum() / _safe_count(has)
    return {"reg": reg, "sigma": sigma, "cls": cls}


def bevtraj_loss(pred: Prediction, batch: Batch, cfg: LossConfig) -> dict[str, torch.Tensor]:
    """All weighted loss terms and their sum.

    Args:
        pred: Output of :meth:`BEVTraj.forward` (aux ``layer_trajs``, ``layer_logits``,
            ``dense_future`` and, with SGCP, ``goal_fde``; ``pred.goals`` may be None without SGCP).
        batch: The batch the prediction was made for.
        cfg: Loss recipe and weights.

    Returns:
        ``goal``, ``center`` (zero without a learned center), ``disp``, ``dense``, the multimodal
        terms of the recipe (paper: ``nll``, ``kl``, ``entropy``, ``aux``, each multiplied by its
        weight and ``multi_weight``; wta: ``reg``, ``sigma``, ``cls``, each multiplied by its
        weight), all averaged over the decoder layers, ``multi`` (their sum) and ``total``.
    """
    gt = batch.agents_future[:, 0, :, :2]
    valid = batch.agents_future_valid[:, 0]
    final, has = final_position(gt, valid)
    zero = gt.new_zeros(())
    aux = pred.aux if pred.aux is not None else PredictionAux()
    trajs = require_aux(aux.layer_trajs, "layer_trajs")
    logits = require_aux(aux.layer_logits, "layer_logits")
    assert len(trajs) == len(logits) > 0
    wta = cfg.recipe == "wta"
    winner = best_mode(trajs[-1], gt, valid) if wta and cfg.shared_winner else None

    out: dict[str, torch.Tensor] = {}
    if pred.goals is not None:
        fde_pred = require_aux(aux.goal_fde, "goal_fde")
        out["goal"] = cfg.goal_weight * goal_loss(
            pred.goals, final, has, cfg.goal_loss, winner, cfg.smooth_l1_beta, cfg.goal_relax
        )
        out["disp"] = cfg.disp_weight * displacement_loss(
            fde_pred, pred.goals, final, has, cfg.smooth_l1_beta
        )
    else:
        out["goal"] = zero
        out["disp"] = zero

    out["center"] = zero
    if aux.goal_center is not None:  # every sample trains the learned center (no winner)
        # Always SmoothL1: a squared center error kept the mode probabilities of the paper's
        # recipe from learning (docs/training.md, "The most probable mode").
        out["center"] = cfg.center_weight * goal_loss(
            aux.goal_center[:, None], final, has, "smooth_l1", None, cfg.smooth_l1_beta
        )

    dense = require_aux(aux.dense_future, "dense_future")
    dense_valid = batch.agents_future_valid & batch.agent_mask[:, :, None]
    out["dense"] = cfg.dense_weight * dense_loss(dense, batch.agents_future, dense_valid)

    if wta:
        weights = {"reg": cfg.reg_weight, "sigma": cfg.sigma_weight, "cls": cfg.cls_weight}
    else:
        weights = {
            "nll": cfg.multi_weight * cfg.nll_weight,
            "kl": cfg.multi_weight * cfg.kl_weight,
            "entropy": cfg.multi_weight * cfg.entropy_weight,
            "aux": cfg.multi_weight * cfg.aux_weight,
        }
    sums = {k: zero for k in weights}
    for traj, logit in zip(trajs, logits, strict=True):
        if wta:
            win = winner if winner is not None else best_mode(traj, gt, valid)
            terms = wta_terms(traj, logit, gt, valid, win, cfg.smooth_l1_beta)
        else:
            terms = multimodal_terms(traj, logit, gt, valid, cfg.mode_target)
        sums = {k: sums[k] + terms[k] for k in weights}
    for k, w in weights.items():
        out[k] = w * sums[k] / len(trajs)
    out["multi"] = sum((out[k] for k in weights), zero)
    out["total"] = out["goal"] + out["center"] + out["disp"] + out["dense"] + out["multi"]
    return out
