"""The MLP baseline: its input layout against a hand-built array, output shapes and ranges, the loss,
configuration checks, and that it overfits one small batch (best mode found and scored highest)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bevtraj.baselines.mlp import MLPBaseline, MLPConfig, mlp_inputs
from bevtraj.conventions import DT, FUTURE_STEPS, NUM_AGENT_FEATURES, PAST_STEPS, AgentFeature
from bevtraj.data.schema import Batch
from bevtraj.model.losses import best_mode, mode_errors
from bevtraj.prediction import Predictor

from .wta_check import assert_weighted_wta_loss

COLS = (AgentFeature.X, AgentFeature.Y, AgentFeature.VX, AgentFeature.VY,
        AgentFeature.SIN_HEADING, AgentFeature.COS_HEADING)  # fmt: skip
SCALE = (10.0, 10.0, 10.0, 10.0, 1.0, 1.0)


def make_batch(b: int = 3, n: int = 4, seed: int = 0) -> Batch:
    """Random features (every column distinct), random validity, straight-ish target futures."""
    g = torch.Generator().manual_seed(seed)
    past = torch.randn(b, n, PAST_STEPS, NUM_AGENT_FEATURES, generator=g) * 5.0
    past_valid = torch.rand(b, n, PAST_STEPS, generator=g) > 0.3
    past_valid[:, 0, -1] = True
    speed = torch.rand(b, 1, generator=g) * 8.0 + 2.0
    curve = (torch.rand(b, 1, generator=g) - 0.5) * 0.2
    t = torch.arange(1, FUTURE_STEPS + 1, dtype=torch.float32) * DT
    future = torch.zeros(b, n, FUTURE_STEPS, 4)
    future[:, 0, :, 0] = speed * t
    future[:, 0, :, 1] = curve * speed * t**2
    future[:, 1:, :, :2] = torch.randn(b, n - 1, 1, 2, generator=g) * 10
    agent_mask = torch.ones(b, n, dtype=torch.bool)
    agent_mask[0, -1] = False  # a padded slot
    return Batch(
        agents_past=past,
        agents_past_valid=past_valid,
        agents_future=future,
        agents_future_valid=torch.ones(b, n, FUTURE_STEPS, dtype=torch.bool),
        agent_mask=agent_mask,
        agent_types=torch.zeros(b, n, dtype=torch.long),
        ego_slot=torch.ones(b, dtype=torch.long),
        future_keyframe=torch.ones(b, FUTURE_STEPS, dtype=torch.bool),
        target_to_ego=torch.zeros(b, 3),
        target_world=torch.zeros(b, 3, dtype=torch.float64),
    )


def _np_inputs(batch: Batch, neighbours: int) -> np.ndarray:
    past = batch.agents_past.numpy()
    pv = batch.agents_past_valid.numpy()
    mask = batch.agent_mask.numpy()
    b, n = mask.shape
    out = np.zeros((b, PAST_STEPS * 7 + neighbours * 7), np.float32)
    for i in range(b):
        row = []
        for t in range(PAST_STEPS):
            v = float(pv[i, 0, t])
            row += [past[i, 0, t, c] / s * v for c, s in zip(COLS, SCALE, strict=True)] + [v]
        for j in range(neighbours):
            slot = j + 1
            if slot < n and mask[i, slot] and pv[i, slot, -1]:
                row += [past[i, slot, -1, c] / s for c, s in zip(COLS, SCALE, strict=True)] + [1.0]
            else:
                row += [0.0] * 7
        out[i] = row
    return out


@pytest.mark.parametrize("neighbours", [0, 2, 8])
def test_inputs_layout_matches_hand_built_array(neighbours: int) -> None:
    batch = make_batch()
    got = mlp_inputs(batch, neighbours)
    assert got.shape == (3, PAST_STEPS * 7 + neighbours * 7)
    np.testing.assert_allclose(got.numpy(), _np_inputs(batch, neighbours), rtol=1e-6, atol=1e-6)


def test_inputs_zero_for_padded_invalid_and_missing_slots() -> None:
    batch = make_batch()
    x = mlp_inputs(batch, 8).view(3, PAST_STEPS + 8, 7)
    # Sample 0, slot 3 is padded: neighbour row 2 (slot 3) is zero even if its features are not.
    assert torch.all(x[0, PAST_STEPS + 2] == 0)
    # Only N - 1 = 3 neighbours exist: rows 3..7 are zeros everywhere.
    assert torch.all(x[:, PAST_STEPS + 3 :] == 0)
    # Invalid target steps are zero rows (validity flag 0 included).
    invalid = ~batch.agents_past_valid[:, 0]
    assert bool(invalid.any())
    assert torch.all(x[:, :PAST_STEPS][invalid] == 0)
    valid_rows = x[:, :PAST_STEPS][~invalid]
    assert torch.all(valid_rows[:, 6] == 1)
    # Garbage in padded / invalid entries changes nothing.
    noisy = make_batch()
    noisy.agents_past[0, 3] = 1e6
    noisy.agents_past[:, 0][invalid] = -1e6
    torch.testing.assert_close(mlp_inputs(noisy, 8), mlp_inputs(batch, 8))


def test_forward_shapes_probabilities_and_sigmas() -> None:
    model = MLPBaseline(MLPConfig(), num_modes=6)
    assert isinstance(model, Predictor)
    batch = make_batch()
    pred = model(batch)
    assert pred.trajs.shape == (3, 6, FUTURE_STEPS, 5) and pred.probs.shape == (3, 6)
    assert pred.goals is None
    torch.testing.assert_close(pred.probs.sum(-1), torch.ones(3))
    assert bool((pred.probs > 0).all())
    assert bool((pred.trajs[..., 2:4] >= MLPConfig().sigma_min).all())
    assert bool((pred.trajs[..., 4].abs() < 1).all())
    trajs, logits = pred.aux.layer_trajs, pred.aux.layer_logits
    assert isinstance(trajs, list) and isinstance(logits, list) and len(trajs) == len(logits) == 1
    assert trajs[0] is pred.trajs
    torch.testing.assert_close(logits[0].softmax(-1), pred.probs)


def test_means_integrate_per_step_velocities() -> None:
    model = MLPBaseline(MLPConfig(hidden_dim=32), num_modes=2)
    batch = make_batch()
    last = model.net.last
    with torch.no_grad():
        last.weight.zero_()
        assert last.bias is not None
        last.bias.zero_()
        # Output layout: K logits, then per mode T x (vx, vy, sx, sy, rho); vx = 0.5 (units of 10 m/s).
        bias = last.bias.view(-1)
        raw = bias[2:].view(2, FUTURE_STEPS, 5)
        raw[0, :, 0] = 0.5
        raw[1, :, 1] = -0.3
    pred = model.predict(batch)
    t = torch.arange(1, FUTURE_STEPS + 1, dtype=torch.float32) * DT
    torch.testing.assert_close(pred.trajs[:, 0, :, 0], (5.0 * t).expand(3, -1))
    torch.testing.assert_close(pred.trajs[:, 0, :, 1], torch.zeros(3, FUTURE_STEPS))
    torch.testing.assert_close(pred.trajs[:, 1, :, 1], (-3.0 * t).expand(3, -1))
    sigma = torch.nn.functional.softplus(torch.tensor(0.0)) + MLPConfig().sigma_min
    torch.testing.assert_close(pred.trajs[..., 2:4], sigma.expand(3, 2, FUTURE_STEPS, 2))


def test_loss_terms_are_the_weighted_wta_terms() -> None:
    cfg = MLPConfig(hidden_dim=64, reg_weight=2.0, sigma_weight=0.5, cls_weight=3.0)
    model = MLPBaseline(cfg, num_modes=4)
    batch = make_batch()
    batch.agents_future_valid[1, 0, 30:] = False
    assert_weighted_wta_loss(model, batch, reg=2.0, sigma=0.5, cls=3.0)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"hidden_dim": 0}, "hidden_dim"),
        ({"num_layers": 1}, "num_layers"),
        ({"neighbours": -1}, "neighbours"),
        ({"sigma_min": 0.0}, "sigma_min"),
    ],
)
def test_bad_config_is_rejected(kw: dict[str, float], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        MLPBaseline(MLPConfig(**kw), num_modes=6)  # type: ignore[arg-type]


def test_bad_num_modes_is_rejected() -> None:
    with pytest.raises(ValueError, match="num_modes"):
        MLPBaseline(MLPConfig(), num_modes=0)


def test_predict_restores_train_mode_and_has_no_grad() -> None:
    model = MLPBaseline(MLPConfig(hidden_dim=32), num_modes=3).train()
    pred = model.predict(make_batch())
    assert model.training and not pred.trajs.requires_grad


def test_overfits_one_small_batch() -> None:
    torch.manual_seed(0)
    model = MLPBaseline(MLPConfig(hidden_dim=64), num_modes=6)
    batch = make_batch(b=4, seed=1)
    gt, valid = batch.agents_future[:, 0, :, :2], batch.agents_future_valid[:, 0]

    def best_ade() -> float:
        with torch.no_grad():
            ade, _ = mode_errors(model(batch).trajs[..., :2], gt, valid)
        return float(ade.min(dim=1).values.mean())

    before = best_ade()
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    for _ in range(150):
        opt.zero_grad()
        model.loss(model(batch), batch)["total"].backward()
        opt.step()
    after = best_ade()
    assert after < 0.1 * before and after < 1.0, (before, after)
    pred = model.predict(batch)
    agree = (pred.probs.argmax(-1) == best_mode(pred.trajs, gt, valid)).float().mean().item()
    assert agree >= 0.75


@pytest.mark.parametrize(
    ("field", "value"),
    [("sigma_min", 0.0), ("reg_weight", -1.0), ("cls_weight", -0.5), ("smooth_l1_beta", 0.0)],
)
def test_both_baselines_refuse_a_bad_shared_loss_field(field: str, value: float) -> None:
    from bevtraj.baselines.hdmap import HDMapConfig
    from bevtraj.baselines.mlp import MLPConfig

    for cls in (MLPConfig, HDMapConfig):
        with pytest.raises(ValueError, match=rf"{cls.__name__}\.{field} is out of range"):
            cls(**{field: value}).validate()
        cls().validate()


def test_eval_mode_reports_the_least_risk_mode_first() -> None:
    # model.top_mode=expected_fde acts in eval mode only: training reads the classifier's softmax.
    from bevtraj.nn.top_mode import rank_top_mode

    torch.manual_seed(0)
    model = MLPBaseline(MLPConfig(), num_modes=6, top_mode="expected_fde")
    batch = make_batch(b=16)
    trained = model(batch)
    assert trained.aux is not None and trained.aux.layer_logits is not None
    torch.testing.assert_close(trained.probs, trained.aux.layer_logits[0].softmax(-1))
    pred = model.predict(batch)
    torch.testing.assert_close(pred.probs, rank_top_mode(pred.trajs, trained.probs, "expected_fde"))
    with pytest.raises(ValueError, match="top_mode"):
        MLPBaseline(MLPConfig(), num_modes=6, top_mode="mean")
