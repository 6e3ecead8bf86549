"""BEV map-segmentation head (per-class sigmoid over ``BEVClass`` channels), its loss and IoU.

Classes are independent binary maps (a lane divider lies on drivable area), so the head predicts one
logit per class and cell, trained with sigmoid focal loss (as BEVFusion's map head) or plain BCE.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from bevtraj.conventions import BEVClass
from bevtraj.model.sensor_encoder.neck import conv_bn_relu

NUM_CLASSES = len(BEVClass)
CLASS_NAMES: tuple[str, ...] = tuple(c.name.lower() for c in BEVClass)
SEG_LOSSES: tuple[str, ...] = ("focal", "bce")
"""The head's losses: sigmoid focal loss (gamma 2, as BEVFusion's map head) and plain BCE."""


class BEVSegHead(nn.Module):
    """Two 3x3 conv + BN + ReLU layers and a 1x1 classifier.

    Args:
        in_channels: C_bev of the incoming BEV map.
        hidden_channels: Width of the conv layers.
        num_classes: Output classes (``len(BEVClass)``).
        loss: ``"focal"`` (sigmoid focal loss, gamma 2) or ``"bce"``.

    Shapes:
        forward: (B, in_channels, H, W) -> logits (B, num_classes, H, W).
    """

    def __init__(
        self, in_channels: int, hidden_channels: int = 64, num_classes: int = NUM_CLASSES, loss: str = "focal"
    ) -> None:
        super().__init__()
        if loss not in SEG_LOSSES:
            raise ValueError(f"BEVSegHead loss must be one of {SEG_LOSSES}, got {loss!r}")
        self.loss_type = loss
        self.num_classes = num_classes
        self.body = nn.Sequential(
            conv_bn_relu(in_channels, hidden_channels), conv_bn_relu(hidden_channels, hidden_channels)
        )
        self.classifier = nn.Conv2d(hidden_channels, num_classes, 1)
        # Start from a low prior (rare classes) so early focal-loss gradients are not dominated by negatives.
        assert self.classifier.bias is not None
        nn.init.constant_(self.classifier.bias, -2.0)

    def forward(self, bev: torch.Tensor) -> torch.Tensor:
        return self.classifier(self.body(bev))

    def loss(self, logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Mean per-cell loss against (B, num_classes, H', W') 0/1 labels (resized to the logits)."""
        target = labels_to_grid(labels, logits.shape[-1]).to(logits.dtype)
        if target.shape != logits.shape:
            raise ValueError(
                f"bev_labels give {tuple(target.shape)}, the head predicts {tuple(logits.shape)}"
            )
        if self.loss_type == "bce":
            return F.binary_cross_entropy_with_logits(logits, target)
        return sigmoid_focal_loss(logits, target)


def sigmoid_focal_loss(logits: torch.Tensor, target: torch.Tensor, gamma: float = 2.0) -> torch.Tensor:
    """Mean of ``(1 - p_t)^gamma * BCE`` (Lin et al.), no alpha weighting."""
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p = torch.sigmoid(logits)
    p_t = p * target + (1 - p) * (1 - target)
    return ((1 - p_t) ** gamma * ce).mean()


def labels_to_grid(labels: torch.Tensor, size: int) -> torch.Tensor:
    """(B, C, H, W) label rasters over the same +-R extent -> (B, C, size, size).

    When H is a multiple of ``size`` a coarse cell is positive if any of its fine cells is (max pool,
    so one-cell-wide lane dividers survive); otherwise the nearest fine cell is taken.

    Raises:
        ValueError: ``labels`` is not (B, C, H, W) with H == W.
    """
    if labels.dim() != 4 or labels.shape[-1] != labels.shape[-2]:
        raise ValueError(f"bev_labels must be (B, C, H, H), got {tuple(labels.shape)}")
    h = labels.shape[-1]
    if h == size:
        return labels
    if h % size == 0:
        return F.max_pool2d(labels.float(), h // size).to(labels.dtype)
    return F.interpolate(labels.float(), size=(size, size), mode="nearest-exact").to(labels.dtype)


def iou_counts(
    probs: torch.Tensor, labels: torch.Tensor, threshold: float = 0.5
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-class intersection and union counts of thresholded predictions.

    Args:
        probs: (B, C, H, W) probabilities.
        labels: (B, C, H, W) 0/1 (any numeric dtype).
        threshold: A cell is predicted positive when ``probs >= threshold``.

    Returns:
        intersection (C,) and union (C,) as int64 sums over batch and cells.
    """
    if probs.shape != labels.shape:
        raise ValueError(f"iou_counts: probs {tuple(probs.shape)} and labels {tuple(labels.shape)} differ")
    pred = probs >= threshold
    gt = labels > 0
    inter = (pred & gt).sum(dim=(0, 2, 3))
    union = (pred | gt).sum(dim=(0, 2, 3))
    return inter.long(), union.long()


def iou_from_counts(intersection: torch.Tensor, union: torch.Tensor) -> list[float]:
    """Per-class IoU = intersection / union (NaN where the union is empty: class never seen nor predicted)."""
    return [
        float(i) / float(u) if int(u) > 0 else float("nan") for i, u in zip(intersection, union, strict=True)
    ]
