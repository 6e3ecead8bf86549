"""AdamW: the fused kernel where allowed, the same updates as PyTorch's per-tensor loop."""

from __future__ import annotations

from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch

from bevtraj.train.optimizer import adamw
from bevtraj.train.trainer import fit

from .standin import StandInModel
from .test_resume import config, data


def _params(seed: int) -> list[torch.nn.Parameter]:
    gen = torch.Generator().manual_seed(seed)
    return [torch.nn.Parameter(torch.randn(shape, generator=gen)) for shape in ((7, 5), (5,), (3, 4, 2))]


def test_fused_on_cpu_and_same_updates_as_the_per_tensor_loop() -> None:
    fused_params, loop_params = _params(0), _params(0)
    fused = adamw(fused_params, lr=1e-2, weight_decay=0.01, betas=(0.8, 0.99))
    loop = torch.optim.AdamW(loop_params, lr=1e-2, weight_decay=0.01, betas=(0.8, 0.99), foreach=False)
    assert fused.defaults["fused"] is True
    gen = torch.Generator().manual_seed(1)
    for _ in range(25):
        for a, b in zip(fused_params, loop_params, strict=True):
            g = torch.randn(a.shape, generator=gen)
            a.grad, b.grad = g.clone(), g.clone()
        fused.step()
        loop.step()
    for a, b, start in zip(fused_params, loop_params, _params(0), strict=True):
        assert (a - start).abs().max() > 0.01  # the steps moved every tensor far beyond the tolerance
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_not_fused_when_not_allowed_or_not_floating() -> None:
    assert adamw(_params(0), lr=1e-3, weight_decay=0.0, allow_fused=False).defaults["fused"] is None
    mixed = [*_params(0), torch.nn.Parameter(torch.zeros(3, dtype=torch.long), requires_grad=False)]
    assert adamw(mixed, lr=1e-3, weight_decay=0.0).defaults["fused"] is None


@pytest.mark.parametrize(("precision", "fused"), [("32-true", True), ("bf16-mixed", None)])
def test_training_picks_the_kernel_by_precision(tmp_path: Path, precision: str, fused: bool | None) -> None:
    # Lightning refuses gradient clipping (optim.grad_clip 5) with a fused optimizer under mixed
    # precision; the run must train there with the per-tensor loop instead.
    cfg = config(tmp_path, precision, f"train.precision={precision}", "train.max_epochs=1")
    assert cfg.optim.grad_clip > 0
    pl.seed_everything(0, verbose=False)
    result = fit(cfg, model=StandInModel(), datamodule=data(), loggers=False)
    assert result.global_step > 0
    assert result.module.trainer.optimizers[0].defaults["fused"] is fused
