"""``bevtraj demo`` end to end at a toy budget: every model trained by steps, scored, drawn."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bevtraj.commands.demo import (
    WALL_BUDGET_S,
    PictureJob,
    PretrainPlan,
    RunSummary,
    ScoreJob,
    run_comparison,
    wall_clock_warning,
)
from bevtraj.data.sources.base import make_source
from bevtraj.eval.evaluate import evaluate
from bevtraj.train.config import load_config
from bevtraj.train.predictor import CheckpointPredictor

TOY: tuple[str, ...] = (
    "data.options.num_scenes={train: 2, val: 1, test: 0}",
    "data.options.workers=1",
    "data.max_val_samples=8",
    "train.val_every_n_steps=2",
)


def test_demo_trains_every_model_for_its_steps_and_writes_the_report(tmp_path: Path) -> None:
    steps = ("train.max_steps=2", "optim.schedule_steps=2", "optim.warmup_steps=1")
    payload = run_comparison(
        tmp_path,
        overrides=TOY,
        plots=2,
        progress=False,
        pretrain=PretrainPlan(epochs=1),
        bevtraj_overrides=steps,
        mlp_overrides=("train.max_steps=3", "optim.schedule_steps=3", "optim.warmup_steps=1"),
        hdmap_overrides=("train.max_steps=3", "optim.schedule_steps=3", "optim.warmup_steps=1"),
        sensor_lane=("HD map (50 m)",),  # trained and scored after BEVTraj, in the sensor lane
    )
    scores = payload["scores"]
    assert list(scores) == ["constant velocity", "CTRV", "MLP", "HD map (50 m)", "trajectory-only", "BEVTraj"]
    assert {b["steps"] for k, b in payload["budgets"].items() if k not in ("MLP", "HD map (50 m)")} == {2}
    assert payload["budgets"]["MLP"]["steps"] == payload["budgets"]["HD map (50 m)"]["steps"] == 3
    for row in scores.values():
        assert row["num_scored"] > 0 and 0.0 <= row["MissRate"] <= 1.0 and row["minFDE1"] >= row["minFDE10"]
    written = json.loads((tmp_path / "results.json").read_text())
    assert written["scores"] == scores
    report = (tmp_path / "results.md").read_text()
    assert "| BEVTraj |" in report and "BEVTraj / constant velocity" in report
    names = {Path(p).name for p in payload["plots"]}
    assert {"explain_window.png", "explain_worlds.png", "explain_channels.png"} <= names
    assert all(Path(p).stat().st_size > 10_000 for p in payload["plots"])
    assert (tmp_path / "learning_curves.png").is_file()
    # The second lane scored the runs without sensors: the same numbers as scoring them here.
    cfg = load_config("demo", [f"data.root={tmp_path / 'world'}", *TOY])
    source = make_source(cfg.data.source, root=cfg.data.root, **dict(cfg.data.options))
    mlp = CheckpointPredictor(tmp_path / "runs" / "mlp" / "checkpoints" / "last.ckpt")
    here = evaluate(
        mlp, source, cfg.data.val_split, protocols=("paper",), progress=False, max_agents=cfg.data.max_agents
    )
    assert {k: scores["MLP"][k] for k in here["protocols"]["paper"]} == here["protocols"]["paper"]
    # The second process drew the pictures; drawing them here (the one-core path) gives the same set.
    trained = (("MLP", "mlp", 3), ("HD map (50 m)", "hdmap", 3), ("BEVTraj", "bevtraj", 2))
    folders = {label: (tmp_path / "runs" / name, steps) for label, name, steps in trained}
    runs = {k: RunSummary(d, d / "checkpoints" / "last.ckpt", n, 0.0) for k, (d, n) in folders.items()}
    d = cfg.data
    job = ScoreJob(d.source, str(d.root), dict(d.options), d.val_split, d.max_agents)
    again = PictureJob(job, tmp_path / "again", 2, cfg.model.bev_range_m).draw(runs, source)
    assert {Path(p).name for p in again} == names


def test_sensor_lane_must_name_a_run_without_sensors(tmp_path: Path) -> None:
    for label in ("BEVTraj", "HD map (30 m)"):
        with pytest.raises(ValueError, match="sensor_lane"):
            run_comparison(tmp_path, overrides=TOY, plots=0, progress=False, sensor_lane=(label,))
    assert not (tmp_path / "world").exists()  # refused before any work


def test_a_demo_past_its_wall_clock_budget_warns_and_one_within_it_does_not() -> None:
    assert wall_clock_warning(WALL_BUDGET_S) is None
    assert wall_clock_warning(30.0, budget_s=60.0) is None
    line = wall_clock_warning(WALL_BUDGET_S + 90.0)
    assert line is not None and "16.5 min" in line and "15 min" in line


def test_a_wall_clock_budget_that_is_not_positive_is_refused_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="wall_budget_s"):
        run_comparison(tmp_path / "out", overrides=TOY, progress=False, wall_budget_s=0.0)
    assert not (tmp_path / "out").exists()
