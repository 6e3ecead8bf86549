"""PaperMetrics (the validation metrics during training): the epoch means equal the devkit-golden
``paper_metrics_per_agent`` on all scored targets at once, over uneven batches, under a simulated
DDP reduction (merged sum states), after reset, and with batches that score nothing."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bevtraj.data.schema import Batch
from bevtraj.eval.metrics import paper_metrics_per_agent
from bevtraj.prediction import Prediction
from bevtraj.train.val_metrics import COLUMNS, PaperMetrics

from .standin import target_batch

T, K = 12, 10
STATES = [*(f"sum_{c}" for c in COLUMNS), "count"]


def _case(b: int, seed: int, no_future: tuple[int, ...] = ()) -> tuple[Prediction, Batch]:
    """A random batch of ``b`` targets; those in ``no_future`` have no valid future step, others
    some invalid steps."""
    g = torch.Generator().manual_seed(seed)
    gt = torch.cumsum(torch.randn(b, T, 2, generator=g), dim=1)
    valid = torch.rand(b, T, generator=g) > 0.2
    valid[:, 0] = True
    for i in no_future:
        valid[i] = False
    batch = target_batch(gt, valid)
    scale = 6.0 * torch.rand(b, 1, 1, 1, generator=g)  # some targets missed, some not
    mu = gt[:, None] + scale * torch.randn(b, K, T, 2, generator=g)
    trajs = torch.cat((mu, torch.ones(b, K, T, 2), torch.zeros(b, K, T, 1)), -1)
    probs = torch.softmax(torch.randn(b, K, generator=g), -1)
    return Prediction(trajs=trajs, probs=probs), batch


CASES = [
    _case(5, 0, no_future=(1,)),
    _case(1, 1),
    _case(7, 2, no_future=(0, 6)),
    _case(3, 3, no_future=(0, 1, 2)),  # scores nothing
    _case(4, 4),
]


def _golden(cases: list[tuple[Prediction, Batch]]) -> dict[str, float]:
    """The mean over every kept target of paper_metrics_per_agent, computed once."""
    trajs, probs, gt, valid = [], [], [], []
    for pred, batch in cases:
        v = batch.agents_future_valid[:, 0].numpy()
        keep = v.any(axis=1)
        trajs.append(pred.trajs[..., :2].float().numpy()[keep])
        probs.append(pred.probs.float().numpy()[keep])
        gt.append(batch.agents_future[:, 0, :, :2].float().numpy()[keep])
        valid.append(v[keep])
    per_agent = paper_metrics_per_agent(
        np.concatenate(trajs), np.concatenate(probs), np.concatenate(gt), np.concatenate(valid)
    )
    return {name: float(np.mean(values)) for name, values in per_agent.items()}


def _values(metric: PaperMetrics) -> dict[str, float]:
    return {name: float(value) for name, value in metric.compute().items()}


def _assert_close(got: dict[str, float], want: dict[str, float]) -> None:
    assert set(got) == set(want) == set(COLUMNS)
    for name in COLUMNS:
        assert got[name] == pytest.approx(want[name], rel=1e-12, abs=1e-12), name


def test_epoch_means_equal_golden_on_the_concatenation() -> None:
    metric = PaperMetrics()
    for pred, batch in CASES:
        metric.update(pred, batch)
    assert int(metric.count) == 5 - 1 + 1 + 7 - 2 + 0 + 4
    want = _golden(CASES)
    assert 0.0 < want["MissRate"] < 1.0  # both outcomes occur
    _assert_close(_values(metric), want)
    for name in COLUMNS:
        assert getattr(metric, f"sum_{name}").dtype == torch.float64


def test_states_are_sums_so_merging_equals_one_metric() -> None:
    # A DDP reduction by sum: two ranks' states merged equal one metric that saw every batch.
    rank0, rank1, single = PaperMetrics(), PaperMetrics(), PaperMetrics()
    for i, (pred, batch) in enumerate(CASES):
        (rank0 if i % 2 == 0 else rank1).update(pred, batch)
        single.update(pred, batch)
    summed = {name: getattr(rank0, name) + getattr(rank1, name) for name in STATES}
    assert torch.equal(summed["count"], single.count)
    for name in STATES[:-1]:  # equal up to the order of the float additions
        assert float(summed[name]) == pytest.approx(float(getattr(single, name)), rel=1e-12), name
    rank0.merge_state(rank1)
    _assert_close(_values(rank0), _values(single))
    _assert_close(_values(rank0), _golden(CASES))


def test_reset_starts_over() -> None:
    metric = PaperMetrics()
    for pred, batch in CASES[:3]:
        metric.update(pred, batch)
    metric.compute()
    metric.reset()
    assert int(metric.count) == 0
    for name in COLUMNS:
        assert float(getattr(metric, f"sum_{name}")) == 0.0
    for pred, batch in CASES[3:]:
        metric.update(pred, batch)
    _assert_close(_values(metric), _golden(CASES[3:]))


def test_a_batch_without_future_adds_nothing() -> None:
    metric = PaperMetrics()
    metric.update(*CASES[3])
    assert int(metric.count) == 0
    assert metric.compute() == {}  # nothing scored: nothing to log
    metric.reset()
    metric.update(*CASES[0])
    before = {name: getattr(metric, name).clone() for name in STATES}
    metric.update(*CASES[3])
    for name, value in before.items():
        assert torch.equal(getattr(metric, name), value), name
