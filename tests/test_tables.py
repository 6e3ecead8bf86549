"""``bevtraj tables``: budgets in optimizer steps, rows read from the results, one real smoke run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from bevtraj.cli import main
from bevtraj.tables.budgets import BUDGETS, Budget
from bevtraj.tables.runner import CONFIG, sensor_stage
from bevtraj.tables.specs import COMPARED, MAP_RANGES, MISSING, TABLES, VARIANTS, Results, render, required
from bevtraj.train.config import load_config
from bevtraj.train.schedule import WarmupCosine


@pytest.mark.parametrize("name", sorted(BUDGETS))
def test_budgets_are_optimizer_steps_with_a_schedule_of_that_length(name: str) -> None:
    budget = BUDGETS[name]
    cfg = load_config("demo", budget.overrides(seed=7))
    assert cfg.train.max_steps == budget.max_steps and cfg.train.max_time is None and cfg.train.seed == 7
    assert cfg.train.max_epochs * budget.steps_per_epoch > budget.max_steps  # the steps bind, not epochs
    o = cfg.optim
    schedule = WarmupCosine.from_epochs(
        o.lr, o.final_lr, o.warmup_epochs, o.schedule_epochs, budget.steps_per_epoch
    )
    assert schedule.total_steps == budget.max_steps
    assert schedule.warmup_steps == round(budget.warmup_fraction * budget.max_steps)
    effective = o.schedule(budget.steps_per_epoch)  # what training uses (step settings win)
    assert effective.total_steps == budget.max_steps
    assert effective.warmup_steps == round(budget.warmup_fraction * budget.max_steps)
    assert cfg.data.options["num_scenes"] == {
        "train": budget.train_scenes,
        "val": budget.val_scenes,
        "test": 0,
    }
    assert f"{budget.max_steps} optimizer steps" in budget.describe()


def _part(minfde10: float, n: int) -> dict[str, object]:
    paper = {"minADE5": 1.0, "minADE10": 0.5, "minFDE1": 3.0, "minFDE10": minfde10, "MissRate": 0.25}
    return {"num_scored": n, "protocols": {"paper": paper}}


def test_rows_come_from_the_right_slices() -> None:
    results = Results()
    for i, key in enumerate(COMPARED):
        results.window[key] = {
            **_part(100.0, 99),
            "slices": {"others": _part(float(i), 10 + i), "ego": _part(50.0 + i, 3), "night": _part(7.0, 4)},
        }
    results.scene["bevtraj"] = {
        "protocols": {
            "scene": {"matched": {"avgMinADE6": 1.5, "ActorCR": 0.0}, "independent": {"avgMinADE6": 2.5}},
            "occupancy": {"gt_hist": {"IoU": 0.782}, "perceived": {"IoU": 0.527}},
        }
    }
    table_i = render(TABLES["I/II"], results, "provenance")
    assert "provenance" in table_i and table_i.count("\n| ") == 1 + len(COMPARED)
    assert (
        "| BEVTraj | 1.0000 | 0.5000 | 3.0000 | 5.0000 | 0.2500 | 15 |" in table_i
    )  # 'others', not the main row
    assert "| constant velocity | 1.0000 | 0.5000 | 3.0000 | 0.0000 | 0.2500 | 10 |" in table_i
    xiii = render(TABLES["XIII"], results, "p")
    assert "| BEVTraj | 1.0000 | 0.5000 | 3.0000 | 55.0000 | 0.2500 | 3 |" in xiii
    iv = render(TABLES["IV"], results, "p")
    assert "| night | BEVTraj | 1.0000 | 0.5000 | 3.0000 | 7.0000 | 0.2500 | 4 |" in iv
    assert f"| rain | MLP | {' | '.join([MISSING] * 5)} | 0 |" in iv  # no rain scene: n/a, 0 windows
    iii = render(TABLES["III"], results, "p")
    assert "| BEVTraj (GT-hist) | 78.2 |" in iii and "| BEVTraj (E2E) | 52.7 |" in iii
    assert f"| constant velocity (E2E) | {MISSING} |" in iii
    x = render(TABLES["X"], results, "p")
    assert "| BEVTraj | before matching | 2.5000 |" in x and "| BEVTraj | after matching | 1.5000 |" in x
    assert "| HD map (50 m) | 1.0000 | 0.5000 | 3.0000 | 3.0000 | 0.2500 | 13 |" in table_i
    assert "HD map" not in x  # Table X: only the models that predict every agent of a frame
    for i, key in enumerate(MAP_RANGES):
        results.window[key] = {"slices": {"others": _part(20.0 + i, 5)}}
    xi = render(TABLES["XI/XII"], results, "p")
    assert "| HD map (30 m) | 1.0000 | 0.5000 | 3.0000 | 20.0000 | 0.2500 | 5 |" in xi
    assert "| HD map (100 m) | 1.0000 | 0.5000 | 3.0000 | 22.0000 | 0.2500 | 5 |" in xi
    assert "| BEVTraj | 1.0000 | 0.5000 | 3.0000 | 5.0000 | 0.2500 | 15 |" in xi
    results.num_modes.update(bevtraj=6, modes_64=64)
    assert "| 6 (default) |" in render(TABLES["VI"], results, "p") and "| 64 |" in render(
        TABLES["VI"], results, "p"
    )


def test_required_evaluations_are_the_union_over_tables() -> None:
    needs = required(["I/II", "III", "X"])
    assert needs["bevtraj"] == {"window", "occupancy", "scene"} and needs["ctrv"] == {"window", "scene"}
    assert "modes_64" not in needs and set(required(list(TABLES))) >= {"modes_64", "ref_ego", "no_sgcp"}


@pytest.mark.slow
def test_smoke_run_writes_the_tables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "t"
    # The label-raster BEV keeps this test short; the tables state the extra override.
    args = [
        "tables",
        "--out",
        str(out),
        "--budget",
        "smoke",
        "--tables",
        "IX",
        "--no-progress",
        "sensor.mode=labels",
    ]
    assert main(args) == 0
    text = (out / "tables.md").read_text()
    assert "### Table IX" in text and "budget smoke: 2 optimizer steps" in text and "seed 0" in text
    assert "sensor.mode=labels" in text and (out / "table_IX.md").is_file()
    payload = json.loads((out / "results.json").read_text())
    assert payload["steps"] == {"bevtraj": 2, "no_positional_keys": 2}
    for key in ("bevtraj", "no_positional_keys"):
        assert math.isfinite(payload["window"][key]["slices"]["others"]["protocols"]["paper"]["minFDE10"])
    # A second run reuses the finished runs (resumed at the budget: no further steps).
    assert main(args) == 0
    assert json.loads((out / "results.json").read_text())["steps"] == payload["steps"]
    assert main(["tables", "--out", str(out), "--tables", "XI"]) == 2
    assert "unknown table(s) XI" in capsys.readouterr().err


def test_hdmap_variants_train_at_their_map_range() -> None:
    ranges = {k: load_config(CONFIG, list(VARIANTS[k].overrides)).hdmap.map_range_m for k in MAP_RANGES}
    assert ranges == {"hdmap_30": 30.0, "hdmap": 50.0, "hdmap_100": 100.0}
    assert all(load_config(CONFIG, list(VARIANTS[k].overrides)).architecture == "hdmap" for k in MAP_RANGES)


def test_sensor_variants_share_one_frozen_pretrained_encoder(tmp_path: Path) -> None:
    configs = {
        k: load_config(CONFIG, list(VARIANTS[k].overrides)) for k in ("mlp", "trajectory_only", "bevtraj")
    }
    models, extra = sensor_stage(configs, [], tmp_path)
    assert models == ["bevtraj"]
    assert extra == [
        f"train.sensor_init={tmp_path / 'pretrain' / 'sensor_pretrain.ckpt'}",
        "train.freeze_sensor=true",
    ]
    cfg = load_config(CONFIG, [*VARIANTS["bevtraj"].overrides, *extra])
    assert cfg.train.freeze_sensor and cfg.train.sensor_init == extra[0].split("=", 1)[1]
    # A value the caller set is never replaced; a label-raster BEV reads no sensors.
    assert sensor_stage(configs, ["train.freeze_sensor=false"], tmp_path) == (["bevtraj"], [])
    assert sensor_stage(configs, ["train.sensor_init=/x.ckpt"], tmp_path) == (["bevtraj"], [])
    labels = {"bevtraj": load_config(CONFIG, ["sensor.mode=labels"])}
    assert sensor_stage(labels, [], tmp_path) == ([], [])


def test_budget_fields() -> None:
    b = Budget("b", 1, 1, "tiny", 30, 4, 40, 4)
    assert b.steps_per_epoch == 10 and b.epochs == 3.0
