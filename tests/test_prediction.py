"""PredictionAux: concatenation of batches and tensor mapping; the agent slots of a predictor."""

from __future__ import annotations

import pytest
import torch

from bevtraj.baselines import ConstantVelocity
from bevtraj.conventions import MAX_AGENTS
from bevtraj.prediction import (
    PredictionAux,
    SamplingLocations,
    WorldPrediction,
    agent_slots,
    concat_predictions,
)

K, T = 2, 4


def _aux(b: int, seed: int) -> PredictionAux:
    g = torch.Generator().manual_seed(seed)
    return PredictionAux(
        layer_trajs=[torch.randn(b, K, T, 5, generator=g) for _ in range(2)],
        layer_logits=[torch.randn(b, K, generator=g) for _ in range(2)],
        goal_fde=torch.rand(b, K, generator=g),
        locations=SamplingLocations(
            encoder_bda=[torch.randn(b, 3, 1, 2, 2, generator=g)],
            itp=torch.randn(b, K, 1, 2, 2, generator=g),
        ),
    )


def _world(b: int, seed: int, aux: PredictionAux | None) -> WorldPrediction:
    z = torch.zeros
    return WorldPrediction(
        trajs=torch.randn(b, K, T, 5),
        probs=torch.full((b, K), 0.5),
        aux=aux,
        trajs_world=z(b, K, T, 2, dtype=torch.float64),
        goals_world=z(b, K, 2, dtype=torch.float64),
        trajs_ego=z(b, K, T, 2, dtype=torch.float64),
        target_world=z(b, 3, dtype=torch.float64),
        target_to_ego=z(b, 3, dtype=torch.float64),
        sample_ids=[f"s/{seed}/{i}" for i in range(b)],
        target_ids=[str(i) for i in range(b)],
    )


def test_concat_joins_every_aux_tensor_along_the_batch() -> None:
    a, b = _aux(2, 1), _aux(3, 2)
    out = concat_predictions([_world(2, 1, a), _world(3, 2, b)]).aux
    assert out is not None and a.layer_trajs is not None and b.layer_trajs is not None
    assert out.layer_trajs is not None and len(out.layer_trajs) == 2
    for got, x, y in zip(out.layer_trajs, a.layer_trajs, b.layer_trajs, strict=True):
        assert torch.equal(got, torch.cat([x, y]))
    assert out.goal_fde is not None and out.goal_fde.shape == (5, K)
    assert out.dense_future is None and out.references is None
    assert out.locations is not None and a.locations is not None and b.locations is not None
    assert torch.equal(
        out.locations.encoder_bda[0], torch.cat([a.locations.encoder_bda[0], b.locations.encoder_bda[0]])
    )
    assert out.locations.itp is not None and out.locations.itp.shape[0] == 5
    assert out.locations.sgcp_bda == [] and out.locations.itr == []


def test_concat_without_aux_and_mixed_layouts() -> None:
    assert concat_predictions([_world(1, 1, None), _world(2, 2, None)]).aux is None
    with pytest.raises(ValueError, match="aux"):
        concat_predictions([_world(1, 1, _aux(1, 1)), _world(2, 2, None)])


def test_map_tensors_reaches_every_tensor() -> None:
    aux = _aux(3, 4)
    head = aux.map_tensors(lambda x: x[:1])
    assert head.layer_logits is not None and all(t.shape[0] == 1 for t in head.layer_logits)
    assert head.goal_fde is not None and head.goal_fde.shape[0] == 1
    assert head.locations is not None and head.locations.itp is not None
    assert head.locations.itp.shape[0] == 1 and head.locations.encoder_bda[0].shape[0] == 1


def test_agent_slots_are_the_callers_then_the_predictors_then_max_agents() -> None:
    class Trained(ConstantVelocity):
        max_agents = 16

    assert agent_slots(Trained()) == 16 and agent_slots(Trained(), 8) == 8
    assert agent_slots(ConstantVelocity()) == MAX_AGENTS and agent_slots(ConstantVelocity(), 4) == 4
