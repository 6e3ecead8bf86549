"""The paper's validation metrics as a ``torchmetrics.Metric``: exact over an epoch and under DDP.

Per-batch means logged with ``batch_size`` are only an approximation of the epoch mean (and under
DDP exact only by accident); :class:`PaperMetrics` keeps float64 sums of each column and the number
of scored targets, all reduced by sum across processes, and divides once at the end. The
per-agent values come from :func:`bevtraj.eval.metrics.paper_metrics_per_agent`, the function
tested against the devkits.
"""

from __future__ import annotations

import numpy as np
import torch
from torchmetrics import Metric

from bevtraj.data.schema import Batch
from bevtraj.eval.metrics import paper_metrics_per_agent
from bevtraj.prediction import Prediction

COLUMNS = ("minADE5", "minADE10", "minFDE1", "minFDE10", "MissRate")
"""The paper's columns, in table order (the names the training module logs as ``val/<name>``)."""


class PaperMetrics(Metric):
    """Mean minADE5, minADE10, minFDE1, minFDE10 and MissRate over the scored targets.

    A target (slot 0) is scored when it has at least one valid future step; the others are left
    out. States: ``sum_<column>`` (float64) and ``count`` (int64), all summed across processes, so
    merging two instances' states equals one instance that saw both inputs.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    sum_minADE5: torch.Tensor
    sum_minADE10: torch.Tensor
    sum_minFDE1: torch.Tensor
    sum_minFDE10: torch.Tensor
    sum_MissRate: torch.Tensor
    count: torch.Tensor

    def __init__(self) -> None:
        super().__init__()
        for name in COLUMNS:
            self.add_state(f"sum_{name}", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros((), dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, pred: Prediction, batch: Batch) -> None:
        """Add the batch's scored targets.

        Args:
            pred: Prediction with trajs (B, K, T, 5) and probs (B, K).
            batch: The batch (target = slot 0).
        """
        valid = batch.agents_future_valid[:, 0].detach().cpu().numpy()
        keep = valid.any(axis=1)
        if not keep.any():
            return
        trajs = pred.trajs[..., :2].detach().float().cpu().numpy()[keep]
        probs = pred.probs.detach().float().cpu().numpy()[keep]
        gt = batch.agents_future[:, 0, :, :2].detach().float().cpu().numpy()[keep]
        per_agent = paper_metrics_per_agent(trajs, np.clip(probs, 0.0, None), gt, valid[keep])
        for name in COLUMNS:
            state: torch.Tensor = getattr(self, f"sum_{name}")
            state += float(np.sum(per_agent[name], dtype=np.float64))
        self.count += int(keep.sum())

    def compute(self) -> dict[str, torch.Tensor]:
        """The means (float64 scalars) by column; empty when no target was scored."""
        count = int(self.count)
        if count == 0:
            return {}
        return {name: getattr(self, f"sum_{name}").double() / count for name in COLUMNS}
