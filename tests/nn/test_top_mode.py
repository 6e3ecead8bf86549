"""The reported top mode (``model.top_mode``) against a brute-force expected-error computation."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bevtraj.nn.top_mode import TOP_MODES, check_top_mode, least_risk_mode, rank_top_mode, with_top_mode
from bevtraj.prediction import Prediction


def _random(b: int = 64, k: int = 6, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    trajs = torch.randn(b, k, 12, 5, generator=g, dtype=torch.float64) * 10.0
    probs = torch.randn(b, k, generator=g, dtype=torch.float64).mul(2.0).softmax(-1)
    return trajs, probs


def _brute_force_choice(trajs: np.ndarray, probs: np.ndarray) -> np.ndarray:
    """Per row, the mode k minimising sum_j p_j * |end_k - end_j|, by explicit loops."""
    b, k = probs.shape
    out = np.empty(b, dtype=np.int64)
    for i in range(b):
        risks = []
        for a in range(k):
            risk = 0.0
            for j in range(k):
                dx, dy = trajs[i, a, -1, :2] - trajs[i, j, -1, :2]
                risk += probs[i, j] * float(np.hypot(dx, dy))
            risks.append(risk)
        out[i] = int(np.argmin(risks))
    return out


def test_least_risk_mode_matches_brute_force() -> None:
    trajs, probs = _random()
    expected = _brute_force_choice(trajs.numpy(), probs.numpy())
    np.testing.assert_array_equal(least_risk_mode(trajs[:, :, -1, :2], probs).numpy(), expected)


def test_expected_fde_moves_the_highest_probability_onto_the_least_risk_mode() -> None:
    trajs, probs = _random(seed=1)
    out = rank_top_mode(trajs, probs, "expected_fde")
    chosen = _brute_force_choice(trajs.numpy(), probs.numpy())
    top = probs.argmax(-1).numpy()
    assert (chosen != top).any()  # the rule has something to do on these rows
    np.testing.assert_array_equal(out.argmax(-1).numpy(), chosen)
    # The values are only exchanged: each row holds the same probabilities, the others untouched.
    np.testing.assert_array_equal(np.sort(out.numpy(), -1), np.sort(probs.numpy(), -1))
    rows = np.arange(len(top))
    np.testing.assert_array_equal(out.numpy()[rows, top], probs.numpy()[rows, chosen])
    untouched = np.ones(probs.shape, dtype=bool)
    untouched[rows, top] = untouched[rows, chosen] = False
    np.testing.assert_array_equal(out.numpy()[untouched], probs.numpy()[untouched])


def test_a_dominant_outlier_loses_the_top_to_the_cluster() -> None:
    # Two near modes carry 0.6 between them, one far mode 0.4: the argmax is the far one, but a
    # guess at the cluster has the lower expected error, 0.4 * 100 against 0.6 * 100.
    trajs = torch.zeros(1, 3, 4, 5)
    trajs[0, 0, -1, 0] = 100.0
    trajs[0, 2, -1, 0] = 1.0
    probs = torch.tensor([[0.4, 0.3, 0.3]])
    out = rank_top_mode(trajs, probs, "expected_fde")
    assert int(out.argmax()) in (1, 2)
    torch.testing.assert_close(out.max(), torch.tensor(0.4))


def test_probability_rule_and_one_mode_change_nothing() -> None:
    trajs, probs = _random()
    assert rank_top_mode(trajs, probs, "probability") is probs
    one = probs[:, :1]
    assert rank_top_mode(trajs[:, :1], one, "expected_fde") is one
    pred = Prediction(trajs, probs)
    assert with_top_mode(pred, "probability") is pred
    ranked = with_top_mode(pred, "expected_fde")
    assert ranked.trajs is trajs and not torch.equal(ranked.probs, probs)


def test_unknown_rule_is_refused_naming_the_key() -> None:
    assert check_top_mode("expected_fde") == "expected_fde"
    assert set(TOP_MODES) == {"probability", "expected_fde"}
    with pytest.raises(ValueError, match="top_mode"):
        rank_top_mode(*_random(b=2), "median")
