"""AdamW for every LightningModule of the project, with PyTorch's fused kernel where it is allowed.

The fused kernel computes the same decoupled-weight-decay Adam update as the per-tensor loop, in one
pass over all parameter tensors: on one CPU thread the tiny BEVTraj's 383 tensors take about 12 ms
per step instead of about 70 ms (``benchmarks/train_throughput.py``). Its results differ from the
loop's only in the last bits of float rounding.

It is not used under Lightning's mixed precision: a fused optimizer unscales the gradients inside its
``step``, which Lightning refuses to combine with gradient clipping.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Final

import lightning.pytorch as pl
import torch
from lightning.pytorch.plugins.precision import MixedPrecision

FUSED_DEVICES: Final[frozenset[str]] = frozenset({"cpu", "cuda"})
"""Device types on which every parameter must live for the fused kernel to be used."""


def mixed_precision(module: pl.LightningModule) -> bool:
    """Whether ``module`` trains under a Lightning mixed-precision plugin (False outside a Trainer)."""
    trainer = module._trainer  # the public property raises when no Trainer is attached
    return trainer is not None and isinstance(trainer.precision_plugin, MixedPrecision)


def adamw(
    params: Iterable[torch.nn.Parameter],
    *,
    lr: float,
    weight_decay: float,
    betas: tuple[float, float] = (0.9, 0.999),
    allow_fused: bool = True,
) -> torch.optim.AdamW:
    """AdamW over ``params``; fused when ``allow_fused`` and every parameter is a floating-point tensor
    on a device of :data:`FUSED_DEVICES` (all on one device type).

    Args:
        params: The trainable parameters.
        lr: Initial learning rate (the schedules set it before every step).
        weight_decay: Decoupled weight decay.
        betas: Adam's (beta1, beta2).
        allow_fused: False under mixed precision (:func:`mixed_precision`).

    Returns:
        The optimizer; ``optimizer.defaults["fused"]`` says which kernel it runs.
    """
    params = list(params)
    devices = {p.device.type for p in params}
    fused = (
        allow_fused
        and len(devices) == 1
        and devices <= FUSED_DEVICES
        and all(p.is_floating_point() for p in params)
    )
    return torch.optim.AdamW(params, lr=lr, betas=betas, weight_decay=weight_decay, fused=fused or None)
