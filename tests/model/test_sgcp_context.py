"""``decoder.sgcp_context``: with BEV, SGCP's goals see the other agents through the scene context
(padded slots excluded); without it they see only the target's history and the BEV (paper)."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from test_bevtraj import make_batch, tiny

from bevtraj.conventions import AgentFeature
from bevtraj.data.schema import Batch
from bevtraj.model.bevtraj import BEVTraj
from bevtraj.model.config import ModelConfig, resolve


def _cfg(sgcp_context: bool) -> ModelConfig:
    cfg = tiny()
    return replace(cfg, decoder=replace(cfg.decoder, sgcp_context=sgcp_context))


def _moved(batch: Batch, slot: int) -> Batch:
    """The batch with agent ``slot`` 3 m further along y at every past step."""
    past = batch.agents_past.clone()
    past[:, slot, :, AgentFeature.Y] += 3.0
    return replace(batch, agents_past=past)


def _goals(model: BEVTraj, batch: Batch) -> torch.Tensor:
    with torch.no_grad():
        goals = model(batch).goals
    assert goals is not None
    return goals


@pytest.mark.parametrize("sgcp_context", [False, True])
def test_goals_see_another_agent_only_through_the_context(sgcp_context: bool) -> None:
    torch.manual_seed(0)
    model = BEVTraj(_cfg(sgcp_context)).eval()
    batch = make_batch(b=2, n=5)
    before, after = _goals(model, batch), _goals(model, _moved(batch, 3))
    if sgcp_context:
        assert (before - after).abs().max() > 1e-4
    else:  # paper: the goals read the target's history and the BEV, not the other agents
        torch.testing.assert_close(before, after, rtol=0, atol=0)


def test_padded_agent_slots_do_not_reach_the_goals() -> None:
    torch.manual_seed(1)
    model = BEVTraj(_cfg(True)).eval()
    batch = make_batch(b=2, n=5)
    mask = batch.agent_mask.clone()
    mask[:, 4] = False
    batch = replace(batch, agent_mask=mask)
    torch.testing.assert_close(_goals(model, batch), _goals(model, _moved(batch, 4)), rtol=0, atol=1e-6)


def test_sgcp_context_needs_sgcp_with_bev() -> None:
    cfg = _cfg(True)
    with pytest.raises(ValueError, match=r"decoder\.sgcp_context"):
        resolve(replace(cfg, use_bev=False))
    without_sgcp = replace(cfg, sgcp=False, decoder=replace(cfg.decoder, goal_offset="metres"))
    with pytest.raises(ValueError, match=r"decoder\.sgcp_context"):
        resolve(without_sgcp)
