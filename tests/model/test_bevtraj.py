"""The full BEVTraj model: invariances, gradients under every switch, BEV sources, validation, overfitting."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from bevtraj.conventions import FUTURE_STEPS, NUM_AGENT_FEATURES, PAST_STEPS, AgentFeature, BEVClass
from bevtraj.data.schema import Batch
from bevtraj.model.bevtraj import BEVTraj
from bevtraj.model.config import ModelConfig, model_preset
from bevtraj.prediction import Prediction

HW = 16


def make_batch(b: int = 2, n: int = 5, seed: int = 0, channels: int = len(BEVClass)) -> Batch:
    """Smooth random agent tracks (target frame: the target at the origin heading +x at "now")."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(-PAST_STEPS + 1, FUTURE_STEPS + 1, dtype=torch.float32) * 0.1  # (21 + 60,)
    start = torch.randn(b, n, 2, generator=g) * 12.0
    start[:, 0] = 0.0
    heading0 = torch.rand(b, n, generator=g) * 6.28 - 3.14
    heading0[:, 0] = 0.0
    speed = torch.rand(b, n, generator=g) * 10.0 + 1.0
    yaw_rate = (torch.rand(b, n, generator=g) - 0.5) * 0.4
    heading = heading0[..., None] + yaw_rate[..., None] * t  # (b, n, 81)
    # Integrate so that "now" (t = 0) is at the start position.
    vel = torch.stack((heading.cos(), heading.sin()), -1) * speed[..., None, None]
    pos = torch.cumsum(vel * 0.1, dim=2)
    pos = pos - pos[:, :, PAST_STEPS - 1 : PAST_STEPS] + start[:, :, None]
    past = torch.zeros(b, n, PAST_STEPS, NUM_AGENT_FEATURES)
    past[..., AgentFeature.X] = pos[:, :, :PAST_STEPS, 0]
    past[..., AgentFeature.Y] = pos[:, :, :PAST_STEPS, 1]
    past[..., AgentFeature.LENGTH] = 4.5
    past[..., AgentFeature.WIDTH] = 1.9
    past[..., AgentFeature.HEIGHT] = 1.6
    past[..., AgentFeature.SIN_HEADING] = heading[:, :, :PAST_STEPS].sin()
    past[..., AgentFeature.COS_HEADING] = heading[:, :, :PAST_STEPS].cos()
    past[..., AgentFeature.VX] = vel[:, :, :PAST_STEPS, 0]
    past[..., AgentFeature.VY] = vel[:, :, :PAST_STEPS, 1]
    past[..., AgentFeature.TYPE_VEHICLE] = 1.0
    past[:, 0, :, AgentFeature.IS_TARGET] = 1.0
    past[:, 1, :, AgentFeature.IS_EGO] = 1.0
    past[..., AgentFeature.TIME_OFFSET] = t[:PAST_STEPS]
    past_valid = torch.rand(b, n, PAST_STEPS, generator=g) > 0.15
    past_valid[..., -1] = True
    future = torch.cat((pos[:, :, PAST_STEPS:], vel[:, :, PAST_STEPS:]), -1)
    future_valid = torch.rand(b, n, FUTURE_STEPS, generator=g) > 0.1
    pose = torch.cat((torch.randn(b, 2, generator=g) * 10.0, torch.rand(b, 1, generator=g) * 6.0 - 3.0), -1)
    return Batch(
        agents_past=past,
        agents_past_valid=past_valid,
        agents_future=future,
        agents_future_valid=future_valid,
        agent_mask=torch.ones(b, n, dtype=torch.bool),
        agent_types=torch.zeros(b, n, dtype=torch.long),
        ego_slot=torch.ones(b, dtype=torch.long),
        future_keyframe=torch.ones(b, FUTURE_STEPS, dtype=torch.bool),
        target_to_ego=pose,
        target_world=torch.zeros(b, 3, dtype=torch.float64),
        bev_features=torch.randn(b, channels, HW, HW, generator=g),
    )


def tiny(**kw: object) -> ModelConfig:
    cfg = replace(model_preset("tiny"), **kw)  # type: ignore[arg-type]
    if not cfg.sgcp:  # speed-relative goal offsets are SGCP's (refused without it)
        cfg = replace(cfg, decoder=replace(cfg.decoder, goal_offset="metres"))
    return cfg


def _outputs(pred: Prediction) -> list[torch.Tensor]:
    assert pred.goals is not None
    trajs = pred.aux.layer_trajs
    assert isinstance(trajs, list)
    return [pred.trajs, pred.probs, pred.goals, *trajs]


def test_forward_shapes_and_aux() -> None:
    cfg = tiny()
    model = BEVTraj(cfg).eval()
    batch = make_batch()
    pred = model(batch)
    k, L = cfg.num_modes, cfg.decoder.num_refine_layers
    assert pred.trajs.shape == (2, k, FUTURE_STEPS, 5) and pred.goals is not None
    assert pred.goals.shape == (2, k, 2)
    torch.testing.assert_close(pred.probs.sum(-1), torch.ones(2))
    ex = pred.aux
    assert ex is not None
    assert isinstance(ex.layer_trajs, list) and len(ex.layer_trajs) == 1 + L
    assert isinstance(ex.goal_fde, torch.Tensor) and ex.goal_fde.shape == (2, k)
    assert isinstance(ex.dense_future, torch.Tensor) and ex.dense_future.shape == (
        2,
        5,
        FUTURE_STEPS,
        4,
    )
    locs = ex.locations
    assert locs is not None
    assert len(locs.encoder_bda) == cfg.encoder.bda.num_layers
    assert len(locs.sgcp_bda) == cfg.decoder.sgcp_bda.num_layers
    assert locs.itp.shape[:2] == (2, k)
    tokens = FUTURE_STEPS // cfg.decoder.steps_per_token  # one ITR token per steps_per_token steps
    assert len(locs.itr) == L and locs.itr[0].shape[:3] == (2, k, tokens)
    pos = ex.sgcp_token_positions
    assert isinstance(pos, torch.Tensor) and pos.shape == (2, cfg.decoder.sgcp_bda.num_queries, 2)
    torch.testing.assert_close(pred.trajs, ex.layer_trajs[-1])


def test_padded_agents_change_no_output() -> None:
    model = BEVTraj(tiny()).eval()
    batch = make_batch(n=4)
    g = torch.Generator().manual_seed(9)
    pad = 2
    padded = replace(
        batch,
        agents_past=torch.cat(
            (batch.agents_past, torch.randn(2, pad, PAST_STEPS, NUM_AGENT_FEATURES, generator=g) * 50), 1
        ),
        agents_past_valid=torch.cat(
            (batch.agents_past_valid, torch.ones(2, pad, PAST_STEPS, dtype=torch.bool)), 1
        ),
        agents_future=torch.cat(
            (batch.agents_future, torch.randn(2, pad, FUTURE_STEPS, 4, generator=g) * 50), 1
        ),
        agents_future_valid=torch.cat(
            (batch.agents_future_valid, torch.ones(2, pad, FUTURE_STEPS, dtype=torch.bool)), 1
        ),
        agent_mask=torch.cat((batch.agent_mask, torch.zeros(2, pad, dtype=torch.bool)), 1),
        agent_types=torch.cat((batch.agent_types, torch.full((2, pad), 3)), 1),
    )
    p1, p2 = model(batch), model(padded)
    for a, b in zip(_outputs(p1), _outputs(p2), strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    d1, d2 = p1.aux.dense_future, p2.aux.dense_future
    assert isinstance(d1, torch.Tensor) and isinstance(d2, torch.Tensor)
    torch.testing.assert_close(d1, d2[:, :4], atol=1e-5, rtol=1e-5)
    l1, l2 = model.loss(p1, batch), model.loss(p2, padded)
    for key in l1:
        torch.testing.assert_close(l1[key], l2[key], atol=1e-4, rtol=1e-5)


def test_permuting_non_target_agents_changes_no_output() -> None:
    model = BEVTraj(tiny()).eval()
    batch = make_batch(n=5)
    perm = torch.tensor([0, 3, 1, 4, 2])  # target stays in slot 0; the ego (slot 1) moves to slot 2
    inv = torch.argsort(perm)
    permuted = replace(
        batch,
        agents_past=batch.agents_past[:, perm],
        agents_past_valid=batch.agents_past_valid[:, perm],
        agents_future=batch.agents_future[:, perm],
        agents_future_valid=batch.agents_future_valid[:, perm],
        agent_mask=batch.agent_mask[:, perm],
        agent_types=batch.agent_types[:, perm],
        ego_slot=inv[batch.ego_slot],
    )
    p1, p2 = model(batch), model(permuted)
    for a, b in zip(_outputs(p1), _outputs(p2), strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    d1, d2 = p1.aux.dense_future, p2.aux.dense_future
    assert isinstance(d1, torch.Tensor) and isinstance(d2, torch.Tensor)
    torch.testing.assert_close(d1[:, perm], d2, atol=1e-5, rtol=1e-5)


SWITCHES: list[dict[str, object]] = [
    {},
    {"pre_encoder": False},
    {"sgcp": False},
    {"positional_keys": False},
    {"sgcp_reference": "ego"},
    {"sgcp_reference": "target"},
    {"use_bev": False},
]


@pytest.mark.parametrize(
    "switch", SWITCHES, ids=lambda s: ",".join(f"{k}={v}" for k, v in s.items()) or "paper"
)
def test_every_parameter_receives_a_gradient(switch: dict[str, object]) -> None:
    model = BEVTraj(tiny(**switch))
    batch = make_batch()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for step in range(2):  # one step first: zero-initialised layers (FiLM, BDA refinement) become non-zero
        opt.zero_grad()
        loss = model.loss(model(batch), batch)["total"]
        assert torch.isfinite(loss)
        loss.backward()
        if step == 0:
            opt.step()
    missing = [n for n, p in model.named_parameters() if p.grad is None or p.grad.abs().max() == 0]
    assert missing == []


def test_switches_change_the_architecture() -> None:
    names = {key: {n for n, _ in BEVTraj(tiny(**s)).named_parameters()} for key, s in
             (("paper", {}), ("no_sgcp", {"sgcp": False}), ("no_bev", {"use_bev": False}))}  # fmt: skip
    assert any(".sgcp." in n for n in names["paper"]) and not any(".sgcp." in n for n in names["no_sgcp"])
    assert any("anchors" in n for n in names["no_sgcp"])
    assert not any("reduce" in n or "deform" in n or "bda" in n for n in names["no_bev"])
    model = BEVTraj(tiny(positional_keys=False))
    assert not model.decoder.itp.deform.positional_keys


def test_bev_sources_and_their_order() -> None:
    model = BEVTraj(tiny()).eval()
    batch = make_batch()
    assert batch.bev_features is not None
    features = batch.bev_features
    ref = model(batch).trajs
    torch.testing.assert_close(model(replace(batch, bev_features=None), bev=features).trajs, ref)
    labels = (features > 0).to(torch.uint8)
    from_labels = model(replace(batch, bev_features=None, bev_labels=labels)).trajs
    torch.testing.assert_close(
        model(replace(batch, bev_features=None), bev=labels.float()).trajs, from_labels
    )
    assert not torch.allclose(from_labels, ref)
    with pytest.raises(ValueError, match="needs a BEV map"):
        model(replace(batch, bev_features=None))
    with pytest.raises(ValueError, match=r"batch\.bev_features must have shape"):
        model(replace(batch, bev_features=torch.zeros(2, 7, HW, HW)))
    # Trajectory-only: the BEV is never read.
    traj_only = BEVTraj(tiny(use_bev=False)).eval()
    torch.testing.assert_close(traj_only(replace(batch, bev_features=None)).trajs, traj_only(batch).trajs)


class _FakeSensorEncoder(nn.Module):
    out_channels = len(BEVClass)

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(1, self.out_channels, 1)
        self.calls = 0

    def forward(self, batch: Batch) -> torch.Tensor:
        self.calls += 1
        return self.conv(torch.ones(batch.batch_size, 1, HW, HW))


def test_sensor_encoder_is_used_and_checked() -> None:
    enc = _FakeSensorEncoder()
    model = BEVTraj(tiny(), sensor_encoder=enc)
    batch = make_batch()
    model(batch)
    assert enc.calls == 1
    bad = _FakeSensorEncoder()
    bad.out_channels = 9
    with pytest.raises(ValueError, match="out_channels"):
        BEVTraj(tiny(), sensor_encoder=bad)


@pytest.mark.parametrize("name", ["agents_past", "agents_future", "target_to_ego", "bev_features"])
def test_nan_input_raises_naming_the_tensor(name: str) -> None:
    model = BEVTraj(tiny())
    batch = make_batch()
    bad = getattr(batch, name).clone()
    bad.view(-1)[3] = float("nan")
    with pytest.raises(ValueError, match=rf"batch\.{name} contains NaN"):
        model(replace(batch, **{name: bad}))
    bad.view(-1)[3] = float("inf")
    with pytest.raises(ValueError, match=rf"batch\.{name} contains NaN or inf"):
        model(replace(batch, **{name: bad}))


def test_nan_bev_argument_and_wrong_shapes_raise() -> None:
    model = BEVTraj(tiny())
    batch = make_batch()
    bev = torch.zeros(2, len(BEVClass), HW, HW)
    bev[0, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="bev contains NaN"):
        model(batch, bev=bev)
    with pytest.raises(ValueError, match=r"batch\.agents_past_valid must have shape"):
        model(replace(batch, agents_past_valid=batch.agents_past_valid[:, :, :5]))
    with pytest.raises(ValueError, match=r"batch\.agent_mask must be bool"):
        model(replace(batch, agent_mask=batch.agent_mask.float()))
    mask = batch.agent_mask.clone()
    mask[1, 0] = False
    with pytest.raises(ValueError, match="slot 0"):
        model(replace(batch, agent_mask=mask))


def test_predict_is_eval_and_no_grad() -> None:
    model = BEVTraj(tiny(decoder=replace(tiny().decoder, dropout=0.5)))
    model.train()
    batch = make_batch()
    p1, p2 = model.predict(batch), model.predict(batch)
    assert model.training
    assert not p1.trajs.requires_grad
    torch.testing.assert_close(p1.trajs, p2.trajs)  # dropout off in predict


def test_presets_and_structured_config() -> None:
    paper = model_preset("paper")
    assert (paper.d_model, paper.num_modes, paper.future_steps) == (256, 10, 60)
    assert (paper.bev_size, paper.bev_range_m, paper.bev_channels) == (128, 51.2, 512)
    assert paper.decoder.num_refine_layers == 5 and paper.decoder.sgcp_bda.num_queries == 256
    assert paper.encoder.bda.num_queries == 256 and paper.encoder.bda.num_layers == 3
    assert paper.encoder.local_layers == 6 and paper.encoder.pre_encoder_layers == 2
    assert paper.encoder.d_model == paper.decoder.sgcp_bda.d_model == 256
    t = model_preset("tiny")
    assert (t.d_model, t.num_modes, t.bev_size, t.decoder.sgcp_bda.num_queries) == (64, 6, 64, 32)
    structured = OmegaConf.structured(ModelConfig)
    merged = OmegaConf.merge(
        structured, OmegaConf.create({"sgcp_reference": "ego", "decoder": {"sgcp_layers": 3}})
    )
    cfg = OmegaConf.to_object(merged)
    assert isinstance(cfg, ModelConfig) and cfg.sgcp_reference == "ego" and cfg.decoder.sgcp_layers == 3
    with pytest.raises(ValueError, match="sgcp_reference"):
        BEVTraj(tiny(sgcp_reference="world"))
    with pytest.raises(ValueError, match="unknown model preset"):
        model_preset("huge")


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["tiny", "paper"])
def test_short_optimisation_overfits(loss: str) -> None:
    # The tiny config with fewer modes / refinement layers, so that 150 Adam steps take ~20 s on one core;
    # with the tiny preset's own losses and with the paper's (squared goal loss).
    from bevtraj.model.config import loss_preset

    torch.manual_seed(0)
    cfg = tiny(num_modes=4, decoder=replace(tiny().decoder, num_refine_layers=1))
    if loss == "paper":
        cfg = replace(cfg, loss=loss_preset("paper"))
    model = BEVTraj(cfg)
    batch = make_batch(b=4, n=4, seed=3)  # fixed random BEV in batch.bev_features
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    gt = batch.agents_future[:, 0, :, :2]
    first = last = ade0 = math.nan
    tail: list[float] = []  # min-ADE of the last 20 steps: one step's reading swings by 2x here
    for step in range(150):
        opt.zero_grad()
        pred = model(batch)
        loss = model.loss(pred, batch)
        loss["total"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        ade = (pred.trajs[..., :2] - gt[:, None]).norm(dim=-1).mean(-1).min(-1).values.mean().item()
        if step == 0:
            first, ade0 = loss["total"].item(), ade
        last = loss["total"].item()
        tail = [*tail, ade][-20:]
    # The squared goal loss of the paper falls by its square; the tiny preset's smooth-L1 goals linearly.
    assert (first - last) / abs(first) >= (0.9 if loss == "paper" else 0.75), (first, last)
    ade1 = sum(tail) / len(tail)
    assert ade1 < 0.25 * ade0, (ade0, ade1)


@pytest.mark.parametrize("loss", ["tiny", "paper", "wta"])
def test_overfitting_makes_the_most_probable_mode_the_best_mode(loss: str) -> None:
    # Mode probabilities must learn which mode fits: after overfitting a small batch, argmax(prob)
    # is the mode with the least ADE + FDE for most targets (the tiny preset's posterior target with
    # its weight and SmoothL1 goals, the paper's losses and the wta cross-entropy alike).
    from bevtraj.model.config import loss_preset
    from bevtraj.model.losses import best_mode

    torch.manual_seed(0)
    # What the classifier learned: reported as it is (top_mode=expected_fde would re-rank it).
    cfg = tiny(num_modes=4, decoder=replace(tiny().decoder, num_refine_layers=1), top_mode="probability")
    if loss != "tiny":
        cfg = replace(cfg, loss=loss_preset(loss))
    model = BEVTraj(cfg)
    batch = make_batch(b=8, n=4, seed=5)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    # Annealed to zero so the model settles: at a constant rate the agreement swung from step to
    # step (8, 5, 7 of 8 at steps 100, 200, 300 on one AMD EPYC), and which step fell in a dip
    # depended on the CPU's float rounding.
    steps = 200
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps)
    for _ in range(steps):
        opt.zero_grad()
        pred = model(batch)
        model.loss(pred, batch)["total"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        schedule.step()
    pred = model.predict(batch)
    best = best_mode(pred.trajs, batch.agents_future[:, 0, :, :2], batch.agents_future_valid[:, 0])
    agree = (pred.probs.argmax(-1) == best).sum().item()
    assert agree >= 6, (agree, pred.probs, best)


def test_eval_mode_reports_the_least_risk_mode_first() -> None:
    # The tiny preset's top_mode=expected_fde re-ranks in eval mode only; the paper's keeps the softmax.
    from bevtraj.nn.top_mode import rank_top_mode

    assert tiny().top_mode == "expected_fde" and ModelConfig().top_mode == "probability"
    torch.manual_seed(0)
    model = BEVTraj(tiny())
    batch = make_batch(b=6)
    trained = model(batch)
    assert trained.aux is not None and trained.aux.layer_logits is not None
    torch.testing.assert_close(trained.probs, trained.aux.layer_logits[-1].softmax(-1))
    pred = model.predict(batch)
    logits = pred.aux.layer_logits if pred.aux is not None else None
    assert logits is not None
    expected = rank_top_mode(pred.trajs, logits[-1].softmax(-1), "expected_fde")
    torch.testing.assert_close(pred.probs, expected)
    with pytest.raises(ValueError, match="top_mode"):
        BEVTraj(tiny(top_mode="median"))


def test_a_training_step_checks_the_batch_once(monkeypatch: pytest.MonkeyPatch) -> None:
    # forward checks the batch at the model's entrance; loss() on that same batch does not again,
    # the scene encoder inside does not either, but loss() on another batch object checks it.
    import bevtraj.model.bevtraj as bevtraj_module
    import bevtraj.model.scene_encoder.encoder as encoder_module

    calls: list[int] = []
    original = bevtraj_module.validate_batch
    monkeypatch.setattr(bevtraj_module, "validate_batch", lambda *a: (calls.append(1), original(*a)))
    encoder_checks: list[int] = []
    check = encoder_module.SceneContextEncoder.validate
    monkeypatch.setattr(
        encoder_module.SceneContextEncoder, "validate", lambda *a: (encoder_checks.append(1), check(*a))
    )
    model = BEVTraj(tiny())
    batch = make_batch()
    model.loss(model(batch), batch)["total"].backward()
    assert (len(calls), len(encoder_checks)) == (1, 0)
    other = make_batch(seed=1)
    bad = replace(other, agents_future=other.agents_future.clone().fill_(float("nan")))
    with pytest.raises(ValueError, match="agents_future"):
        model.loss(model(batch), bad)


def test_the_model_pickles_and_deep_copies_after_a_forward() -> None:
    import copy
    import pickle

    model = BEVTraj(tiny())
    batch = make_batch()
    model(batch)
    twin = pickle.loads(pickle.dumps(copy.deepcopy(model)))
    assert torch.equal(twin.predict(batch).trajs, model.predict(batch).trajs)
