"""The training-recipe losses: per-mode errors, the best mode, the goal forms, winner-takes-all terms,
the ``best`` mode target and :func:`bevtraj_loss` with ``recipe="wta"`` (shared and per-layer winner),
each against an independent numpy / torch.distributions computation."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from bevtraj.data.schema import Batch
from bevtraj.model.config import LossConfig, loss_preset
from bevtraj.model.losses import (
    best_mode,
    bevtraj_loss,
    final_position,
    goal_loss,
    mode_errors,
    multimodal_terms,
    wta_terms,
)
from bevtraj.prediction import Prediction, PredictionAux

B, K, T, N = 3, 4, 7, 3


def _traj(b: int = B, k: int = K, t: int = T, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    mu = torch.randn(b, k, t, 2, generator=g, dtype=torch.float64) * 2.0
    sigma = torch.rand(b, k, t, 2, generator=g, dtype=torch.float64) + 0.3
    rho = (torch.rand(b, k, t, 1, generator=g, dtype=torch.float64) - 0.5) * 1.6
    return torch.cat((mu, sigma, rho), -1)


def _mask() -> torch.Tensor:
    # sample 0: all valid; sample 1: gaps, last valid step 4; sample 2: nothing valid.
    m = torch.ones(B, T, dtype=torch.bool)
    m[1, [1, 5, 6]] = False
    m[2] = False
    return m


def _gt(seed: int = 1) -> torch.Tensor:
    return torch.randn(B, T, 2, generator=torch.Generator().manual_seed(seed), dtype=torch.float64) * 3.0


def _smooth_l1(d: float, beta: float = 1.0) -> float:
    d = abs(d)
    return 0.5 * d * d / beta if d < beta else d - 0.5 * beta


# ---------- independent references ----------


def _np_errors(means: np.ndarray, gt: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ade = np.zeros(means.shape[:2])
    fde = np.zeros(means.shape[:2])
    for b in range(means.shape[0]):
        steps = np.flatnonzero(mask[b])
        if len(steps) == 0:
            continue
        last = steps[-1]
        for k in range(means.shape[1]):
            ade[b, k] = np.mean([np.linalg.norm(means[b, k, t] - gt[b, t]) for t in steps])
            fde[b, k] = np.linalg.norm(means[b, k, last] - gt[b, last])
    return ade, fde


def _mvn_nll(traj: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """(..., 5) GMM step, (..., 2) point -> -log N via torch.distributions."""
    sx, sy, rho = traj[..., 2], traj[..., 3], traj[..., 4]
    cov = torch.stack((torch.stack((sx**2, rho * sx * sy), -1), torch.stack((rho * sx * sy, sy**2), -1)), -2)
    return -torch.distributions.MultivariateNormal(traj[..., :2], covariance_matrix=cov).log_prob(gt)


def _ref_wta(
    traj: torch.Tensor, logits: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor, winner: torch.Tensor
) -> dict[str, float]:
    reg = sig = cls = 0.0
    n_steps, n_samples = int(mask.sum()), 0
    for b in range(traj.shape[0]):
        steps = torch.nonzero(mask[b]).flatten().tolist()
        if not steps:
            continue
        n_samples += 1
        w = int(winner[b])
        for t in steps:
            reg += sum(_smooth_l1(float(traj[b, w, t, c] - gt[b, t, c])) for c in range(2))
            sig += float(_mvn_nll(traj[b, w, t], gt[b, t]))
        lp = logits[b] - torch.logsumexp(logits[b], 0)
        cls += -float(lp[w])
    return {
        "reg": reg / max(n_steps, 1),
        "sigma": sig / max(n_steps, 1),
        "cls": cls / max(n_samples, 1),
    }


# ---------- mode errors, best mode, goal loss ----------


def test_mode_errors_match_numpy_loop_with_gaps() -> None:
    traj, gt, mask = _traj(), _gt(), _mask()
    ade, fde = mode_errors(traj[..., :2], gt, mask)
    assert ade.shape == fde.shape == (B, K)
    want_ade, want_fde = _np_errors(traj[..., :2].numpy(), gt.numpy(), mask.numpy())
    np.testing.assert_allclose(ade.numpy(), want_ade, rtol=1e-12)
    np.testing.assert_allclose(fde.numpy(), want_fde, rtol=1e-12)
    assert torch.all(ade[2] == 0) and torch.all(fde[2] == 0)
    # Garbage (even NaN) at masked GT steps changes nothing.
    gt_nan = torch.where(mask[..., None], gt, torch.full_like(gt, float("nan")))
    ade2, fde2 = mode_errors(traj[..., :2], gt_nan, mask)
    assert torch.equal(ade2, ade) and torch.equal(fde2, fde)


def test_best_mode_is_argmin_of_ade_plus_fde() -> None:
    traj, gt, mask = _traj(seed=3), _gt(), _mask()
    want_ade, want_fde = _np_errors(traj[..., :2].numpy(), gt.numpy(), mask.numpy())
    best = best_mode(traj, gt, mask)
    assert best.dtype == torch.long
    assert best[:2].tolist() == np.argmin(want_ade + want_fde, axis=1)[:2].tolist()
    assert best[2].item() == 0  # no valid step: every score is 0, the lowest index wins


def test_best_mode_ties_pick_the_lowest_index() -> None:
    traj, gt, mask = _traj(seed=4), _gt(), _mask()
    best = best_mode(traj, gt, mask)
    # Copy the best mode of each sample into a lower and a higher slot: the lowest copy wins.
    tied = traj.clone()
    for b in range(B):
        tied[b, :] = traj[b, best[b]] + 5.0  # every mode worse ...
        tied[b, 1] = traj[b, best[b]]  # ... except two exact copies at 1 and 3
        tied[b, 3] = traj[b, best[b]]
    got = best_mode(tied, gt, mask)
    assert got[:2].tolist() == [1, 1]


def test_best_mode_ignores_sigma_and_has_no_gradient() -> None:
    traj, gt, mask = _traj(seed=5), _gt(), _mask()
    wide = traj.clone()
    wide[..., 2:4] = wide[..., 2:4] * 100.0
    assert torch.equal(best_mode(traj, gt, mask), best_mode(wide, gt, mask))
    assert not best_mode(traj.requires_grad_(True), gt, mask).requires_grad


@pytest.mark.parametrize("form", ["squared", "smooth_l1"])
@pytest.mark.parametrize("given", [False, True])
def test_goal_loss_forms_and_index(form: str, given: bool) -> None:
    gt, mask = _gt(), _mask()
    g = torch.Generator().manual_seed(7)
    goals = torch.randn(B, K, 2, generator=g, dtype=torch.float64) * 3.0
    final, has = final_position(gt, mask)
    index = torch.tensor([2, 0, 3]) if given else None
    beta = 0.7
    got = goal_loss(goals, final, has, form, index, beta)

    gn, gtn = goals.numpy(), gt.numpy()
    finals = {0: gtn[0, T - 1], 1: gtn[1, 4]}
    terms = []
    for b, f in finals.items():
        if given:
            k = int(index[b])  # type: ignore[index]
        else:
            k = int(np.argmin([np.linalg.norm(gn[b, j] - f) for j in range(K)]))
        d = gn[b, k] - f
        if form == "squared":
            terms.append(float((d**2).sum()))
        else:
            terms.append(_smooth_l1(d[0], beta) + _smooth_l1(d[1], beta))
    assert got.item() == pytest.approx(np.mean(terms), rel=1e-12)


def test_goal_loss_given_index_differs_from_nearest() -> None:
    final = torch.tensor([[10.0, 0.0]], dtype=torch.float64)
    has = torch.tensor([True])
    goals = torch.tensor([[[0.0, 0.0], [9.0, 0.0], [30.0, 0.0]]], dtype=torch.float64)
    assert goal_loss(goals, final, has, "squared").item() == pytest.approx(1.0)
    assert goal_loss(goals, final, has, "squared", torch.tensor([2])).item() == pytest.approx(400.0)
    # SmoothL1 with beta 1: |dx| = 20 -> 19.5, dy = 0 -> 0.
    assert goal_loss(goals, final, has, "smooth_l1", torch.tensor([2])).item() == pytest.approx(19.5)
    assert goal_loss(goals, final, has, "smooth_l1", torch.tensor([0]), beta=2.0).item() == pytest.approx(9.0)
    # Only the picked goal gets a gradient.
    goals.requires_grad_(True)
    goal_loss(goals, final, has, "squared", torch.tensor([2])).backward()
    assert goals.grad is not None
    assert goals.grad[0, 2].abs().sum() > 0 and goals.grad[0, :2].abs().sum() == 0


@pytest.mark.parametrize("form", ["squared", "smooth_l1"])
def test_relaxed_goal_loss_matches_reference(form: str) -> None:
    # Relaxed WTA: the nearest goal weighs 1 - eps, each of the other K - 1 eps / (K - 1).
    gt, mask = _gt(), _mask()
    goals = torch.randn(B, K, 2, generator=torch.Generator().manual_seed(11), dtype=torch.float64) * 3.0
    final, has = final_position(gt, mask)
    eps, beta = 0.2, 0.7
    got = goal_loss(goals, final, has, form, None, beta, relax=eps)

    gn, gtn = goals.numpy(), gt.numpy()
    terms = []
    for b, f in {0: gtn[0, T - 1], 1: gtn[1, 4]}.items():
        dist = [np.linalg.norm(gn[b, j] - f) for j in range(K)]
        errs = []
        for j in range(K):
            d = gn[b, j] - f
            errs.append(
                float((d**2).sum()) if form == "squared" else _smooth_l1(d[0], beta) + _smooth_l1(d[1], beta)
            )
        win = int(np.argmin(dist))
        terms.append((1 - eps) * errs[win] + eps / (K - 1) * (sum(errs) - errs[win]))
    assert got.item() == pytest.approx(np.mean(terms), rel=1e-12)
    # eps = 0 is the plain winner-takes-all loss.
    assert goal_loss(goals, final, has, form, None, beta, relax=0.0).item() == pytest.approx(
        goal_loss(goals, final, has, form, None, beta).item(), rel=1e-15
    )


def test_relaxed_goal_loss_moves_every_goal_toward_the_truth() -> None:
    final = torch.tensor([[10.0, 0.0]], dtype=torch.float64)
    has = torch.tensor([True])
    goals = torch.tensor([[[0.0, 0.0], [9.0, 0.0], [-30.0, 0.0]]], dtype=torch.float64, requires_grad=True)
    goal_loss(goals, final, has, "smooth_l1", relax=0.1).backward()
    assert goals.grad is not None
    # Descent moves each goal toward x = 10: the dead goal behind the target too, gently.
    step = -goals.grad[0, :, 0]
    assert (step > 0).all()
    assert step[1] > step[2]  # the winner (|dx| = 1, in the SmoothL1 kink) is pulled hardest
    assert step[2] == pytest.approx(0.1 / 2)  # SmoothL1 slope 1 at |dx| = 40, times eps / (K - 1)


# ---------- winner-takes-all ----------


def test_wta_terms_match_reference() -> None:
    traj, gt, mask = _traj(seed=8), _gt(), _mask()
    logits = torch.randn(B, K, generator=torch.Generator().manual_seed(9), dtype=torch.float64)
    winner = torch.tensor([3, 1, 2])
    got = wta_terms(traj, logits, gt, mask, winner)
    want = _ref_wta(traj, logits, gt, mask, winner)
    for key, value in want.items():
        assert got[key].item() == pytest.approx(value, rel=1e-10), key


def test_wta_smooth_l1_beta_is_used() -> None:
    traj, gt, mask = _traj(seed=8), _gt(), _mask()
    logits = torch.zeros(B, K, dtype=torch.float64)
    winner = torch.tensor([0, 2, 1])
    beta = 3.0
    got = wta_terms(traj, logits, gt, mask, winner, beta=beta)["reg"].item()
    total, count = 0.0, 0
    for b in range(B):
        for t in torch.nonzero(mask[b]).flatten().tolist():
            count += 1
            total += sum(_smooth_l1(float(traj[b, winner[b], t, c] - gt[b, t, c]), beta) for c in range(2))
    assert got == pytest.approx(total / count, rel=1e-12)
    assert got != pytest.approx(wta_terms(traj, logits, gt, mask, winner)["reg"].item())


def test_wta_sigma_term_detaches_means_and_trains_spread() -> None:
    traj = _traj(seed=10).requires_grad_(True)
    gt, mask = _gt(), _mask()
    logits = torch.randn(B, K, dtype=torch.float64, requires_grad=True)
    winner = torch.tensor([2, 0, 1])
    terms = wta_terms(traj, logits, gt, mask, winner)
    (g_sigma,) = torch.autograd.grad(terms["sigma"], traj, retain_graph=True)
    assert torch.all(g_sigma[..., :2] == 0)
    assert g_sigma[0, 2, :, 2:].abs().sum() > 0 and g_sigma[1, 0, :, 2:].abs().sum() > 0
    # Only the winner and only valid steps are trained.
    assert torch.all(g_sigma[0, [0, 1, 3]] == 0)
    assert torch.all(g_sigma[1, 0, [1, 5, 6]] == 0) and torch.all(g_sigma[2] == 0)
    # reg trains the winner's means only; cls only the logits.
    (g_reg,) = torch.autograd.grad(terms["reg"], traj, retain_graph=True)
    assert torch.all(g_reg[..., 2:] == 0) and g_reg[0, 2, :, :2].abs().sum() > 0
    assert torch.all(g_reg[0, [0, 1, 3]] == 0)
    g_cls = torch.autograd.grad(terms["cls"], [traj, logits], allow_unused=True)
    assert g_cls[0] is None or torch.all(g_cls[0] == 0)
    assert g_cls[1] is not None and g_cls[1][:2].abs().sum() > 0 and torch.all(g_cls[1][2] == 0)


def test_wta_all_invalid_gives_zeros() -> None:
    traj, gt = _traj(seed=11), _gt()
    logits = torch.zeros(B, K, dtype=torch.float64)
    none = torch.zeros(B, T, dtype=torch.bool)
    out = wta_terms(traj, logits, gt, none, torch.zeros(B, dtype=torch.long))
    assert all(v.item() == 0.0 for v in out.values())


def test_multimodal_best_target_is_cross_entropy_to_best_mode() -> None:
    traj, gt, mask = _traj(seed=12), _gt(), _mask()
    logits = torch.randn(B, K, generator=torch.Generator().manual_seed(13), dtype=torch.float64)
    got = multimodal_terms(traj, logits, gt, mask, mode_target="best")
    ade, fde = _np_errors(traj[..., :2].numpy(), gt.numpy(), mask.numpy())
    best = np.argmin(ade + fde, axis=1)
    lg = logits.numpy()
    ce = [-(lg[b, best[b]] - math.log(np.exp(lg[b]).sum())) for b in (0, 1)]
    assert got["kl"].item() == pytest.approx(float(np.mean(ce)), rel=1e-10)
    # The other terms do not depend on the mode target.
    post = multimodal_terms(traj, logits, gt, mask, mode_target="posterior")
    for key in ("nll", "entropy", "aux"):
        assert got[key].item() == post[key].item(), key
    assert got["kl"].item() != pytest.approx(post["kl"].item())


# ---------- bevtraj_loss with the wta recipe ----------


def _batch(gt: torch.Tensor, mask: torch.Tensor, fut_all: torch.Tensor, valid_all: torch.Tensor) -> Batch:
    b, n = fut_all.shape[:2]
    fut = fut_all.clone()
    fut[:, 0, :, :2] = gt
    valid = valid_all.clone()
    valid[:, 0] = mask
    agent_mask = torch.ones(b, n, dtype=torch.bool)
    agent_mask[:, -1] = False
    return Batch(
        agents_past=torch.zeros(b, n, 21, 16),
        agents_past_valid=torch.ones(b, n, 21, dtype=torch.bool),
        agents_future=fut,
        agents_future_valid=valid,
        agent_mask=agent_mask,
        agent_types=torch.zeros(b, n, dtype=torch.long),
        ego_slot=torch.zeros(b, dtype=torch.long),
        future_keyframe=torch.ones(b, T, dtype=torch.bool),
        target_to_ego=torch.zeros(b, 3),
        target_world=torch.zeros(b, 3, dtype=torch.float64),
    )


def _inputs() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(40)
    fut_all = torch.randn(B, N, T, 4, generator=g, dtype=torch.float64)
    valid_all = torch.rand(B, N, T, generator=g) > 0.3
    return _gt(), _mask(), fut_all, valid_all


def _prediction(trajs: list[torch.Tensor], goals: torch.Tensor) -> Prediction:
    logits = [
        torch.randn(B, K, generator=torch.Generator().manual_seed(20 + i), dtype=torch.float64)
        for i in range(len(trajs))
    ]
    aux = PredictionAux(
        layer_trajs=trajs,
        layer_logits=logits,
        goal_fde=torch.rand(B, K, generator=torch.Generator().manual_seed(29), dtype=torch.float64),
        dense_future=torch.randn(
            B, N, T, 4, generator=torch.Generator().manual_seed(31), dtype=torch.float64
        ),
    )
    return Prediction(trajs[-1], logits[-1].softmax(-1), goals, aux)


def _layers_with_known_winners(gt: torch.Tensor) -> tuple[list[torch.Tensor], list[list[int]]]:
    """Two layers: mode w[l][b] is near the GT, the others far; the winners differ between layers."""
    winners = [[0, 1, 0], [2, 3, 1]]
    layers = []
    for layer, ws in enumerate(winners):
        traj = _traj(seed=50 + layer)
        traj[..., :2] = traj[..., :2] + 30.0  # far from the GT ...
        for b, w in enumerate(ws):
            traj[b, w, :, :2] = gt[b] + 0.1 * traj[b, w, :, :2].sin()  # ... except the winner
        layers.append(traj)
    return layers, winners


def _goals_nearest_not_winner(gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Goal 0 sits 0.5 m from the final GT, the last layer's winners' goals 3 m away, the rest 40 m."""
    final, _ = final_position(gt, mask)
    goals = final[:, None].repeat(1, K, 1) + 40.0
    goals[:, 0] = final + torch.tensor([0.5, 0.0], dtype=torch.float64)
    for b, w in enumerate([2, 3, 1]):
        goals[b, w] = final[b] + torch.tensor([0.0, 3.0], dtype=torch.float64)
    return goals


def test_wta_loss_keys_and_weights() -> None:
    gt, mask, fut_all, valid_all = _inputs()
    layers, winners = _layers_with_known_winners(gt)
    pred = _prediction(layers, _goals_nearest_not_winner(gt, mask))
    cfg = replace(loss_preset("wta"), reg_weight=2.0, sigma_weight=0.3, cls_weight=0.7)
    out = bevtraj_loss(pred, _batch(gt, mask, fut_all, valid_all), cfg)
    assert set(out) == {"reg", "sigma", "cls", "goal", "center", "disp", "dense", "multi", "total"}
    assert all(torch.isfinite(v) for v in out.values())
    assert out["center"].item() == 0.0  # no learned goal center in this prediction
    trajs, logits = pred.aux.layer_trajs, pred.aux.layer_logits
    assert isinstance(trajs, list) and isinstance(logits, list)
    shared = torch.tensor(winners[-1])
    refs = [_ref_wta(t, lg, gt, mask, shared) for t, lg in zip(trajs, logits, strict=True)]
    for key, weight in (("reg", 2.0), ("sigma", 0.3), ("cls", 0.7)):
        want = weight * float(np.mean([r[key] for r in refs]))
        assert out[key].item() == pytest.approx(want, rel=1e-10), key
    assert out["multi"].item() == pytest.approx(sum(out[k].item() for k in ("reg", "sigma", "cls")))
    parts = ("goal", "disp", "dense", "multi")
    assert out["total"].item() == pytest.approx(sum(out[k].item() for k in parts), rel=1e-12)


def test_shared_winner_trains_the_winners_goal() -> None:
    gt, mask, fut_all, valid_all = _inputs()
    layers, winners = _layers_with_known_winners(gt)
    goals = _goals_nearest_not_winner(gt, mask)
    pred = _prediction(layers, goals)
    batch = _batch(gt, mask, fut_all, valid_all)
    cfg = loss_preset("wta")
    assert cfg.shared_winner and cfg.goal_loss == "smooth_l1" and cfg.goal_weight == 1.0
    # Each valid sample's winner goal is 3 m off in y: SmoothL1 (beta 1) = 2.5.
    shared = bevtraj_loss(pred, batch, cfg)
    assert shared["goal"].item() == pytest.approx(2.5, rel=1e-12)
    # Per-layer winners: the goal loss takes the nearest goal (0.5 m off in x: 0.125).
    own = bevtraj_loss(pred, batch, replace(cfg, shared_winner=False))
    assert own["goal"].item() == pytest.approx(0.125, rel=1e-12)
    # The displacement loss does not depend on the winner.
    assert own["disp"].item() == shared["disp"].item()
    # Only the winners' goals receive a gradient with the shared winner.
    goals.requires_grad_(True)
    bevtraj_loss(_prediction(layers, goals), batch, cfg)["goal"].backward()
    assert goals.grad is not None
    for b, w in enumerate(winners[-1][:2]):
        assert goals.grad[b, w].abs().sum() > 0
        assert goals.grad[b, [k for k in range(K) if k != w]].abs().sum() == 0
    assert torch.all(goals.grad[2] == 0)


def test_per_layer_winners_without_shared_winner() -> None:
    gt, mask, fut_all, valid_all = _inputs()
    layers, winners = _layers_with_known_winners(gt)
    for traj, ws in zip(layers, winners, strict=True):
        assert best_mode(traj, gt, mask)[:2].tolist() == ws[:2]
    pred = _prediction(layers, _goals_nearest_not_winner(gt, mask))
    batch = _batch(gt, mask, fut_all, valid_all)
    cfg = replace(loss_preset("wta"), shared_winner=False)
    out = bevtraj_loss(pred, batch, cfg)
    trajs, logits = pred.aux.layer_trajs, pred.aux.layer_logits
    assert isinstance(trajs, list) and isinstance(logits, list)
    refs = [
        _ref_wta(t, lg, gt, mask, torch.tensor(ws)) for t, lg, ws in zip(trajs, logits, winners, strict=True)
    ]
    for key, weight in (("reg", cfg.reg_weight), ("sigma", cfg.sigma_weight), ("cls", cfg.cls_weight)):
        want = weight * float(np.mean([r[key] for r in refs]))
        assert out[key].item() == pytest.approx(want, rel=1e-10), key
    # The shared winner makes layer 0 train a far mode: a much larger regression term.
    shared = bevtraj_loss(pred, batch, loss_preset("wta"))
    assert shared["reg"].item() > 5.0 * out["reg"].item()


@pytest.mark.parametrize("shared", [True, False])
def test_wta_sample_without_future_contributes_nothing(shared: bool) -> None:
    gt, mask, fut_all, valid_all = _inputs()
    valid_all[2] = False  # sample 2: no valid future for any agent
    layers, _ = _layers_with_known_winners(gt)
    pred = _prediction(layers, _goals_nearest_not_winner(gt, mask))
    cfg = replace(loss_preset("wta"), shared_winner=shared)
    full = bevtraj_loss(pred, _batch(gt, mask, fut_all, valid_all), cfg)

    def head(x: torch.Tensor) -> torch.Tensor:
        return x[:2]

    assert pred.goals is not None and pred.aux is not None
    sub = Prediction(pred.trajs[:2], pred.probs[:2], pred.goals[:2], pred.aux.map_tensors(head))
    part = bevtraj_loss(sub, _batch(gt[:2], mask[:2], fut_all[:2], valid_all[:2]), cfg)
    for key, value in full.items():
        assert value.item() == pytest.approx(part[key].item(), rel=1e-10), key


def test_wta_preset_and_paper_recipe_differ() -> None:
    wta = loss_preset("wta")
    assert wta == LossConfig(
        recipe="wta", shared_winner=True, goal_loss="smooth_l1", goal_weight=1.0, disp_weight=1.0
    )
    assert loss_preset("paper") == LossConfig()
    with pytest.raises(ValueError, match="bogus"):
        loss_preset("bogus")
    gt, mask, fut_all, valid_all = _inputs()
    layers, _ = _layers_with_known_winners(gt)
    pred = _prediction(layers, _goals_nearest_not_winner(gt, mask))
    paper = bevtraj_loss(pred, _batch(gt, mask, fut_all, valid_all), LossConfig())
    assert {"nll", "kl", "entropy", "aux"} <= set(paper) and "reg" not in paper
