"""Hand-built samples and a small stand-in model with the BEVTraj interface, for the plumbing tests.

The stand-in only exists here (never in src): forward(batch) -> Prediction, loss(pred, batch) ->
{"total", ...}. It has dropout, so resume tests also check that the dropout RNG stream survives.
"""

from __future__ import annotations

import lightning.pytorch as pl
import numpy as np
import torch
from torch import nn
from torch.utils.data import Dataset

from bevtraj.conventions import FUTURE_STEPS, NUM_AGENT_FEATURES, PAST_STEPS, AgentFeature, AgentType
from bevtraj.data.schema import Batch, Sample
from bevtraj.prediction import Prediction

N_AGENTS = 3


def target_batch(gt: torch.Tensor, valid: torch.Tensor) -> Batch:
    """A batch of ``B`` targets (slot 0) with futures ``gt`` (B, T, 2) valid where ``valid`` (B, T);
    slot 1 is an always-valid ego; everything else zeros."""
    b, t = gt.shape[:2]
    fut = torch.zeros(b, 2, t, 4)
    fut[:, 0, :, :2] = gt
    fv = torch.ones(b, 2, t, dtype=torch.bool)
    fv[:, 0] = valid
    return Batch(
        agents_past=torch.zeros(b, 2, PAST_STEPS, NUM_AGENT_FEATURES),
        agents_past_valid=torch.ones(b, 2, PAST_STEPS, dtype=torch.bool),
        agents_future=fut,
        agents_future_valid=fv,
        agent_mask=torch.ones(b, 2, dtype=torch.bool),
        agent_types=torch.zeros(b, 2, dtype=torch.long),
        ego_slot=torch.ones(b, dtype=torch.long),
        future_keyframe=torch.ones(b, t, dtype=torch.bool),
        target_to_ego=torch.zeros(b, 3),
        target_world=torch.zeros(b, 3, dtype=torch.float64),
    )


def straight_sample(index: int, speed: float, yaw_rate: float = 0.0) -> Sample:
    """A target moving along +x (target frame) at ``speed`` m/s, curving with ``yaw_rate``; 2 others."""
    t_past = (np.arange(PAST_STEPS) - (PAST_STEPS - 1)) * 0.1
    t_fut = np.arange(1, FUTURE_STEPS + 1) * 0.1
    past = np.zeros((N_AGENTS, PAST_STEPS, NUM_AGENT_FEATURES), np.float32)
    fut = np.zeros((N_AGENTS, FUTURE_STEPS, 4), np.float32)
    for a in range(N_AGENTS):
        offset = 5.0 * a
        heading_p = yaw_rate * t_past
        heading_f = yaw_rate * t_fut
        past[a, :, AgentFeature.X] = speed * t_past + offset
        past[a, :, AgentFeature.Y] = 0.5 * speed * yaw_rate * t_past**2 + offset
        past[a, :, AgentFeature.VX] = speed * np.cos(heading_p)
        past[a, :, AgentFeature.VY] = speed * np.sin(heading_p)
        past[a, :, AgentFeature.COS_HEADING] = np.cos(heading_p)
        past[a, :, AgentFeature.SIN_HEADING] = np.sin(heading_p)
        past[a, :, AgentFeature.LENGTH] = 4.5
        past[a, :, AgentFeature.WIDTH] = 1.9
        past[a, :, AgentFeature.TYPE_VEHICLE] = 1.0
        past[a, :, AgentFeature.TIME_OFFSET] = t_past
        fut[a, :, 0] = speed * t_fut + offset
        fut[a, :, 1] = 0.5 * speed * yaw_rate * t_fut**2 + offset
        fut[a, :, 2] = speed * np.cos(heading_f)
        fut[a, :, 3] = speed * np.sin(heading_f)
    past[0, :, AgentFeature.IS_TARGET] = 1.0
    return Sample(
        sample_id=f"toy/{index}/t",
        scene="toy",
        time_index=index,
        target_id="t",
        agent_ids=("t", "a", "b"),
        agent_types=np.full(N_AGENTS, int(AgentType.VEHICLE), np.int64),
        agent_mask=np.ones(N_AGENTS, bool),
        ego_slot=1,
        agents_past=past,
        agents_past_valid=np.ones((N_AGENTS, PAST_STEPS), bool),
        agents_future=fut,
        agents_future_valid=np.ones((N_AGENTS, FUTURE_STEPS), bool),
        future_keyframe=np.ones(FUTURE_STEPS, bool),
        target_to_ego=np.array([2.0 * index % 7, -1.0, 0.1 * index], np.float64),
        target_world=np.array([100.0 + index, 50.0, 0.3], np.float64),
        tags=frozenset({"rain"} if index % 2 else set()),
    )


class ToyDataset(Dataset[Sample]):
    """``n`` samples with speeds 2..12 m/s and small yaw rates."""

    def __init__(self, n: int, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.params = [(float(rng.uniform(2, 12)), float(rng.uniform(-0.1, 0.1))) for _ in range(n)]

    def __len__(self) -> int:
        return len(self.params)

    def __getitem__(self, i: int) -> Sample:
        speed, yaw = self.params[i]
        return straight_sample(i, speed, yaw)


class StandInModel(nn.Module):
    """MLP over the target's past x, y -> K trajectories (B, K, T, 5) and mode probabilities."""

    def __init__(self, modes: int = 3, hidden: int = 32, dropout: float = 0.2) -> None:
        super().__init__()
        self.modes = modes
        self.net = nn.Sequential(
            nn.Linear(PAST_STEPS * 2, hidden),
            nn.ReLU(),
            nn.Dropout(dropout),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
        )
        self.traj = nn.Linear(hidden, modes * FUTURE_STEPS * 2)
        self.logits = nn.Linear(hidden, modes)

    def forward(self, batch: Batch) -> Prediction:
        x = batch.agents_past[:, 0, :, :2].flatten(1) / 10.0
        h = self.net(x)
        b = x.shape[0]
        xy = self.traj(h).view(b, self.modes, FUTURE_STEPS, 2) * 10.0
        sig = torch.ones_like(xy)
        trajs = torch.cat([xy, sig, torch.zeros_like(xy[..., :1])], dim=-1)
        probs = self.logits(h).softmax(-1)
        return Prediction(trajs=trajs, probs=probs, goals=xy[:, :, -1])

    def loss(self, pred: Prediction, batch: Batch) -> dict[str, torch.Tensor]:
        gt = batch.agents_future[:, 0, :, :2]
        err = (pred.trajs[..., :2] - gt[:, None]).norm(dim=-1).mean(-1)  # (B, K)
        best = err.argmin(-1)
        reg = err.gather(1, best[:, None]).mean()
        cls = nn.functional.nll_loss(pred.probs.clamp_min(1e-9).log(), best)
        return {"total": reg + cls, "reg": reg, "cls": cls}

    def predict(self, batch: Batch) -> Prediction:
        self.eval()
        with torch.no_grad():
            return self(batch)


class SaveWeightsPerRank(pl.Callback):
    """Each rank writes its final weights (and the samples it trained on) to ``folder``."""

    def __init__(self, folder: str) -> None:
        self.folder = folder
        self.seen: list[str] = []

    def on_train_batch_start(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, batch: Batch, i: int
    ) -> None:
        self.seen.extend(batch.sample_ids)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        state = {k: v.detach().cpu().clone() for k, v in pl_module.state_dict().items()}
        torch.save({"state": state, "seen": self.seen}, f"{self.folder}/rank{trainer.global_rank}.pt")
