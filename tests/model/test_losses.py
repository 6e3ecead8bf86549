"""Every loss term against an independent numpy / torch.distributions computation on small cases."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from bevtraj.data.schema import Batch
from bevtraj.model.config import LossConfig
from bevtraj.model.losses import (
    bevtraj_loss,
    dense_loss,
    displacement_loss,
    final_position,
    gaussian_entropy,
    gaussian_nll,
    goal_loss,
    multimodal_terms,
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


# ---------- independent references (numpy, loops) ----------


def _np_nll(mu: np.ndarray, s: np.ndarray, rho: float, x: np.ndarray) -> float:
    cov = np.array([[s[0] ** 2, rho * s[0] * s[1]], [rho * s[0] * s[1], s[1] ** 2]])
    d = x - mu
    return float(0.5 * d @ np.linalg.inv(cov) @ d + 0.5 * np.log(np.linalg.det(cov)) + np.log(2 * np.pi))


def _np_entropy(s: np.ndarray, rho: float) -> float:
    cov_det = s[0] ** 2 * s[1] ** 2 * (1 - rho**2)
    return float(1.0 + np.log(2 * np.pi) + 0.5 * np.log(cov_det))


def _np_multimodal(
    traj: np.ndarray, logits: np.ndarray, gt: np.ndarray, mask: np.ndarray
) -> dict[str, float]:
    nll_sum = kl_sum = ent_sum = aux_sum = 0.0
    n_samples = 0
    n_steps = int(mask.sum())
    for b in range(traj.shape[0]):
        steps = np.flatnonzero(mask[b])
        if len(steps) == 0:
            continue
        n_samples += 1
        prior = np.exp(logits[b] - logits[b].max())
        prior /= prior.sum()
        nll_k = np.array(
            [
                sum(_np_nll(traj[b, k, t, :2], traj[b, k, t, 2:4], traj[b, k, t, 4], gt[b, t]) for t in steps)
                for k in range(traj.shape[1])
            ]
        )
        log_post = np.log(prior) - nll_k
        post = np.exp(log_post - log_post.max())
        post /= post.sum()
        nll_sum += float((post * nll_k).sum())
        kl_sum += float(
            sum(p * (math.log(p) - math.log(q)) for p, q in zip(post, prior, strict=True) if p > 0)
        )
        ent_k = [
            np.mean([_np_entropy(traj[b, k, t, 2:4], traj[b, k, t, 4]) for t in steps]) for k in range(K)
        ]
        ent_sum += max(ent_k)
        last = steps[-1]
        scores = []
        for k in range(traj.shape[1]):
            d = np.linalg.norm(traj[b, k, :, :2] - gt[b], axis=-1)
            scores.append(d[steps].mean() + d[last])
        aux_sum += min(scores)
    return {
        "nll": nll_sum / max(n_steps, 1),
        "kl": kl_sum / max(n_samples, 1),
        "entropy": ent_sum / max(n_samples, 1),
        "aux": aux_sum / max(n_samples, 1),
    }


# ---------- tests ----------


def test_final_position_is_last_valid_step() -> None:
    gt, mask = _gt(), _mask()
    final, has = final_position(gt, mask)
    assert has.tolist() == [True, True, False]
    np.testing.assert_allclose(final[0].numpy(), gt[0, T - 1].numpy())
    np.testing.assert_allclose(final[1].numpy(), gt[1, 4].numpy())
    np.testing.assert_allclose(final[2].numpy(), [0.0, 0.0])


def test_goal_and_displacement_losses_match_hand_computation() -> None:
    gt, mask = _gt(), _mask()
    goals = torch.randn(B, K, 2, dtype=torch.float64) * 3.0
    fde_pred = torch.rand(B, K, dtype=torch.float64) * 6.0
    final, has = final_position(gt, mask)
    g, gtn, f = goals.numpy(), gt.numpy(), fde_pred.numpy()
    finals = {0: gtn[0, T - 1], 1: gtn[1, 4]}
    want_goal = np.mean([min(((g[b, k] - finals[b]) ** 2).sum() for k in range(K)) for b in (0, 1)])

    def smooth_l1(x: float, y: float) -> float:
        d = abs(x - y)
        return 0.5 * d * d if d < 1.0 else d - 0.5

    want_disp = np.mean(
        [np.mean([smooth_l1(f[b, k], np.linalg.norm(g[b, k] - finals[b])) for k in range(K)]) for b in (0, 1)]
    )
    assert goal_loss(goals, final, has).item() == pytest.approx(want_goal, rel=1e-9)
    assert displacement_loss(fde_pred, goals, final, has).item() == pytest.approx(want_disp, rel=1e-9)


def test_displacement_loss_does_not_move_goals() -> None:
    gt, mask = _gt(), _mask()
    goals = torch.randn(B, K, 2, dtype=torch.float64, requires_grad=True)
    fde = torch.rand(B, K, dtype=torch.float64, requires_grad=True)
    final, has = final_position(gt, mask)
    displacement_loss(fde, goals, final, has).backward()
    assert goals.grad is None and fde.grad is not None and fde.grad.abs().sum() > 0


def test_dense_loss_matches_hand_computation() -> None:
    g = torch.Generator().manual_seed(3)
    dense = torch.randn(2, N, T, 4, generator=g, dtype=torch.float64)
    fut = torch.randn(2, N, T, 4, generator=g, dtype=torch.float64)
    valid = torch.rand(2, N, T, generator=g) > 0.4
    d, f, v = dense.numpy(), fut.numpy(), valid.numpy()
    total, count = 0.0, 0
    for idx in zip(*np.nonzero(v), strict=True):
        total += np.abs(d[idx] - f[idx]).sum()
        count += 1
    assert dense_loss(dense, fut, valid).item() == pytest.approx(total / count, rel=1e-9)


def test_gaussian_nll_and_entropy_match_torch_distributions() -> None:
    traj = _traj()
    gt = _gt()
    mu = traj[..., :2]
    sx, sy, rho = traj[..., 2], traj[..., 3], traj[..., 4]
    cov = torch.stack((torch.stack((sx**2, rho * sx * sy), -1), torch.stack((rho * sx * sy, sy**2), -1)), -2)
    dist = torch.distributions.MultivariateNormal(mu, covariance_matrix=cov)
    want_nll = -dist.log_prob(gt[:, None].expand_as(mu))
    torch.testing.assert_close(gaussian_nll(traj, gt), want_nll)
    torch.testing.assert_close(gaussian_entropy(traj), dist.entropy())


def test_multimodal_terms_match_hand_computation() -> None:
    traj, gt, mask = _traj(), _gt(), _mask()
    logits = torch.randn(B, K, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
    got = multimodal_terms(traj, logits, gt, mask)
    want = _np_multimodal(traj.numpy(), logits.numpy(), gt.numpy(), mask.numpy())
    for key, value in want.items():
        assert got[key].item() == pytest.approx(value, rel=1e-7), key


def test_multimodal_posterior_is_detached_and_kl_trains_the_prior() -> None:
    traj, gt, mask = _traj().requires_grad_(True), _gt(), _mask()
    logits = torch.randn(B, K, dtype=torch.float64, requires_grad=True)
    terms = multimodal_terms(traj, logits, gt, mask)
    # The NLL is weighted by a detached posterior: no gradient into the logits.
    (g_nll,) = torch.autograd.grad(terms["nll"], logits, allow_unused=True, retain_graph=True)
    assert g_nll is None or g_nll.abs().max() == 0
    (g_kl,) = torch.autograd.grad(terms["kl"], logits)
    assert g_kl.abs().max() > 0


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


def _prediction(layers: int = 3) -> Prediction:
    trajs = [_traj(seed=10 + i) for i in range(layers)]
    logits = [
        torch.randn(B, K, generator=torch.Generator().manual_seed(20 + i), dtype=torch.float64)
        for i in range(layers)
    ]
    goals = torch.randn(B, K, 2, generator=torch.Generator().manual_seed(30), dtype=torch.float64)
    aux = PredictionAux(
        layer_trajs=trajs,
        layer_logits=logits,
        goal_fde=torch.rand(B, K, dtype=torch.float64),
        dense_future=torch.randn(
            B, N, T, 4, generator=torch.Generator().manual_seed(31), dtype=torch.float64
        ),
    )
    return Prediction(trajs[-1], logits[-1].softmax(-1), goals, aux)


def _inputs() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(40)
    fut_all = torch.randn(B, N, T, 4, generator=g, dtype=torch.float64)
    valid_all = torch.rand(B, N, T, generator=g) > 0.3
    return _gt(), _mask(), fut_all, valid_all


def test_bevtraj_loss_weights_and_layer_average() -> None:
    gt, mask, fut_all, valid_all = _inputs()
    batch = _batch(gt, mask, fut_all, valid_all)
    pred = _prediction()
    cfg = LossConfig()
    out = bevtraj_loss(pred, batch, cfg)

    final, has = final_position(gt, mask)
    assert pred.goals is not None
    assert out["goal"].item() == pytest.approx(15.0 * goal_loss(pred.goals, final, has).item())
    fde = pred.aux.goal_fde
    assert isinstance(fde, torch.Tensor)
    assert out["disp"].item() == pytest.approx(5.0 * displacement_loss(fde, pred.goals, final, has).item())
    dense_valid = batch.agents_future_valid & batch.agent_mask[:, :, None]
    dense = pred.aux.dense_future
    assert isinstance(dense, torch.Tensor)
    assert out["dense"].item() == pytest.approx(dense_loss(dense, batch.agents_future, dense_valid).item())
    trajs, logits = pred.aux.layer_trajs, pred.aux.layer_logits
    assert isinstance(trajs, list) and isinstance(logits, list)
    per_layer = [
        _np_multimodal(t.numpy(), lg.numpy(), gt.numpy(), mask.numpy())
        for t, lg in zip(trajs, logits, strict=True)
    ]
    for key, weight in (("nll", 1.0), ("kl", 10.0), ("entropy", 10.0), ("aux", 100.0)):
        want = weight * float(np.mean([p[key] for p in per_layer]))
        assert out[key].item() == pytest.approx(want, rel=1e-7), key
    parts = ("goal", "disp", "dense", "nll", "kl", "entropy", "aux")
    assert out["total"].item() == pytest.approx(sum(out[k].item() for k in parts), rel=1e-12)


def test_masked_steps_and_padded_agents_do_not_contribute() -> None:
    gt, mask, fut_all, valid_all = _inputs()
    pred = _prediction()
    base = bevtraj_loss(pred, _batch(gt, mask, fut_all, valid_all), LossConfig())
    # Garbage (even NaN) at every masked GT step and in the padded agent's future.
    gt2 = torch.where(mask[..., None], gt, torch.full_like(gt, float("nan")))
    effective = valid_all.clone()
    effective[:, 0] = mask
    fut2 = torch.where(effective[..., None], fut_all, torch.full_like(fut_all, 1e6))
    fut2[:, -1] = float("nan")  # padded agent (agent_mask False)
    changed = bevtraj_loss(pred, _batch(gt2, mask, fut2, valid_all), LossConfig())
    for key, value in base.items():
        assert torch.equal(value, changed[key]), key


def test_sample_without_future_contributes_nothing() -> None:
    gt, mask, fut_all, valid_all = _inputs()
    valid_all[2] = False  # sample 2 has no valid future at all (target and agents)
    pred = _prediction()
    full = bevtraj_loss(pred, _batch(gt, mask, fut_all, valid_all), LossConfig())

    def head(x: torch.Tensor) -> torch.Tensor:
        return x[:2]

    assert pred.goals is not None and pred.aux is not None
    sub = Prediction(pred.trajs[:2], pred.probs[:2], pred.goals[:2], pred.aux.map_tensors(head))
    part = bevtraj_loss(sub, _batch(gt[:2], mask[:2], fut_all[:2], valid_all[:2]), LossConfig())
    for key, value in full.items():
        assert value.item() == pytest.approx(part[key].item(), rel=1e-10), key


def test_all_invalid_batch_gives_zero_loss() -> None:
    gt, mask, fut_all, valid_all = _inputs()
    batch = _batch(gt, torch.zeros_like(mask), fut_all, torch.zeros_like(valid_all))
    out = bevtraj_loss(_prediction(), batch, LossConfig())
    assert all(v.item() == 0.0 for v in out.values())


def test_no_goals_gives_zero_goal_terms() -> None:
    gt, mask, fut_all, valid_all = _inputs()
    pred = _prediction()
    pred.goals = None
    out = bevtraj_loss(pred, _batch(gt, mask, fut_all, valid_all), LossConfig())
    assert out["goal"].item() == 0.0 and out["disp"].item() == 0.0 and out["aux"].item() > 0


@pytest.mark.parametrize("missing", ["layer_trajs", "layer_logits", "goal_fde", "dense_future", "aux"])
def test_loss_names_the_aux_field_a_prediction_lacks(missing: str) -> None:
    pred = _prediction()
    assert pred.aux is not None
    aux = None if missing == "aux" else dataclasses.replace(pred.aux, **{missing: None})
    pred = Prediction(pred.trajs, pred.probs, pred.goals, aux)
    with pytest.raises(ValueError, match="layer_trajs" if missing == "aux" else f"'{missing}'"):
        bevtraj_loss(pred, _batch(*_inputs()), LossConfig())
