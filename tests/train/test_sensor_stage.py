"""The pre-training plan of the demo and the tables: its checks, and that it reaches the checkpoint."""

from __future__ import annotations

from pathlib import Path

import pytest

from bevtraj.train.config import load_config
from bevtraj.train.pretrain import read_pretrain_checkpoint
from bevtraj.train.sensor_stage import PretrainPlan, pretrain_sensor_encoder


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"epochs": 0}, "epochs"),
        ({"batch_size": 0}, "batch_size"),
        ({"lr": 0.0}, "lr"),
        ({"loss": "dice"}, "'dice'"),
    ],
)
def test_plan_refuses_bad_values_naming_them(kwargs: dict[str, object], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        PretrainPlan(**kwargs)  # type: ignore[arg-type]


@pytest.mark.slow
def test_plan_loss_and_learning_rate_reach_the_checkpoint(tmp_path: Path) -> None:
    cfg = load_config(
        "demo",
        [
            f"data.root={tmp_path / 'world'}",
            "data.options.num_scenes={train: 1, val: 1, test: 0}",
            "data.options.workers=1",
        ],
    )
    plan = PretrainPlan(epochs=1, batch_size=8, lr=3e-3, loss="bce")
    metrics = pretrain_sensor_encoder(cfg, tmp_path / "seg.ckpt", plan, progress=False)
    recipe = read_pretrain_checkpoint(tmp_path / "seg.ckpt")["recipe"]
    got = (recipe["loss"], recipe["lr"], recipe["epochs"], recipe["seed"])
    assert got == ("bce", 3e-3, 1, cfg.train.seed)
    assert 0.0 <= metrics["mean_iou"] <= 1.0


def test_plan_describes_itself_in_words() -> None:
    assert PretrainPlan(epochs=2, batch_size=1, loss="bce").describe() == (
        "2 epochs of map segmentation (1 frame a step, bce loss)"
    )
    assert PretrainPlan(epochs=1, batch_size=4).describe() == (
        "1 epoch of map segmentation (4 frames a step, focal loss)"
    )
