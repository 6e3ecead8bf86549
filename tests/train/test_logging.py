"""What the training loop writes to the CSV log: step metrics at every logged step only, and the
per-term gradient norms at the first logged step after every ``train.diagnostics_every_n_steps``."""

from __future__ import annotations

import csv
import logging
import warnings
from pathlib import Path

import pytest

from bevtraj.train.lightning_quiet import expect_eval_modules, quiet_lightning
from bevtraj.train.module import BEVTrajModule
from bevtraj.train.schedule import OptimConfig
from bevtraj.train.trainer import fit

from .standin import StandInModel
from .test_bev_cache import SensorModel
from .test_resume import config, data


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_step_metrics_and_gradient_norms_reach_the_log(tmp_path: Path) -> None:
    cfg = config(
        tmp_path,
        "logs",
        "train.max_epochs=2",  # 6 batches per epoch: optimizer steps 0..11
        "train.log_every_n_steps=3",
        "train.diagnostics_every_n_steps=4",
    )
    result = fit(cfg, model=StandInModel(), datamodule=data())
    rows = _rows(result.run_dir / "csv" / "metrics.csv")
    train_steps = sorted({int(r["step"]) for r in rows if r.get("train/loss")})
    assert train_steps == [2, 5, 8, 11]  # Lightning writes step metrics every 3rd step
    for row in rows:
        if row.get("train/loss"):
            assert row["train/lr"] and row["diag/mode_entropy"]
    grad_columns = [c for c in rows[0] if c.startswith("diag/grad_")]
    assert grad_columns, "no gradient norm was written"
    # Computed at the first logged step and at the first logged step >= 4 steps later (2, 8);
    # Lightning repeats a step metric's last value at the logged steps in between.
    norms = {int(r["step"]): tuple(r[c] for c in grad_columns) for r in rows if r.get("train/loss")}
    assert norms[5] == norms[2] and norms[11] == norms[8] and norms[8] != norms[2]
    assert all(float(v) >= 0.0 for values in norms.values() for v in values if v)


@pytest.mark.parametrize("every", [0])
def test_no_gradient_norms_when_off(tmp_path: Path, every: int) -> None:
    cfg = config(tmp_path, "off", "train.max_epochs=1", f"train.diagnostics_every_n_steps={every}")
    result = fit(cfg, model=StandInModel(), datamodule=data())
    header = (result.run_dir / "csv" / "metrics.csv").read_text().splitlines()[0]
    assert "diag/grad_" not in header and "train/loss" in header


def test_lightning_advert_is_not_logged_but_its_other_messages_are(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.INFO):
        fit(config(tmp_path, "quiet", "train.max_epochs=1"), model=StandInModel(), datamodule=data())
    messages = [record.getMessage() for record in caplog.records]
    assert any("GPU available" in m for m in messages)  # Lightning's own start-up lines still show
    assert not any("litlogger" in m for m in messages)


def test_only_the_pytree_deprecation_warning_is_silenced() -> None:
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        quiet_lightning()
        warnings.warn("`isinstance(treespec, LeafSpec)` is deprecated, use ...", FutureWarning, stacklevel=1)
        warnings.warn("something else is deprecated", FutureWarning, stacklevel=1)
    assert [str(w.message) for w in seen] == ["something else is deprecated"]


def test_eval_mode_warning_is_silenced_only_for_the_expected_count() -> None:
    message = "Found {} module(s) in eval mode at the start of training. This may lead to ..."
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        expect_eval_modules(5)
        for n in (5, 6, 15):
            warnings.warn(message.format(n), UserWarning, stacklevel=1)
    assert [str(w.message) for w in seen] == [message.format(6), message.format(15)]
    with pytest.raises(ValueError, match="positive count"):
        expect_eval_modules(0)


def test_frozen_modules_are_the_modules_lightning_finds_in_eval_mode() -> None:
    module = BEVTrajModule(SensorModel(), OptimConfig(), freeze_sensor=True).train()
    in_eval = [name for name, m in module.named_modules() if not m.training]  # as Lightning counts
    assert in_eval and all(name.startswith("model.sensor_encoder") for name in in_eval)
    assert module.frozen_modules == len(in_eval)
    assert BEVTrajModule(SensorModel(), OptimConfig()).frozen_modules == 0
