"""Train the models the chosen tables need, evaluate them, write the tables (``bevtraj tables``).

1. Generates the embedded world of the budget (``DIR/world``; reused when present).
2. Pre-trains the sensor encoder once on the train split's frames (the demo's first stage,
   :mod:`bevtraj.train.sensor_stage`; reused when present), so that every BEVTraj variant that reads
   sensors trains on top of it with the encoder kept fixed, as the demo does. Overrides that set
   ``train.sensor_init`` or ``train.freeze_sensor`` themselves turn this off.
3. Trains every model a chosen table needs with :func:`bevtraj.train.trainer.fit` on the packaged
   ``demo`` config plus the budget's and the model's overrides (``DIR/runs/<budget>-seed<seed>/<model>``);
   a run whose ``last.ckpt`` already holds the budget is resumed, i.e. not trained again (after
   changing extra overrides, use a fresh ``DIR``).
4. Scores each model on the whole val split, once per evaluation it needs: per window (the
   ``paper`` protocol, the ego added as a target, per-tag slices) and scene-level (``scene``: the
   joint worlds; ``occupancy``: GT-hist and E2E with the tracking-error model seeded by ``seed``).
5. Writes ``DIR/tables.md`` (every table with its command, budget and seed), ``DIR/table_<n>.md``
   per table and ``DIR/results.json`` (the raw results).
"""

from __future__ import annotations

import json
import shlex
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bevtraj.tables.budgets import Budget
from bevtraj.tables.specs import OCCUPANCY, SCENE, TABLES, VARIANTS, WINDOW, Results, render, required
from bevtraj.train.sensor_stage import (
    DEFAULT_PRETRAIN,
    frozen_sensor_overrides,
    pretrain_checkpoint,
    pretrain_sensor_encoder,
)

CONFIG = "demo"
"""The packaged training config every model starts from (the demo's recipe)."""


def table_files(key: str) -> str:
    """``I/II`` -> ``table_I-II.md``."""
    return f"table_{key.replace('/', '-')}.md"


def generate_tables(
    out: Path,
    budget: Budget,
    *,
    tables: Sequence[str] | None = None,
    seed: int = 0,
    overrides: Sequence[str] = (),
    command: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Produce the chosen tables (all by default) at ``budget`` under ``out``.

    Args:
        out: Output folder (world, runs, tables, results).
        budget: How much every model trains.
        tables: Table keys (see :data:`bevtraj.tables.specs.TABLES`); None = all.
        seed: Seed of every training run and of the tracking-error model.
        overrides: Extra ``key=value`` overrides of every trained model (stated in the tables).
        command: The command line to state in each table (default: reconstructed).
        progress: Show progress bars.

    Returns:
        ``{"tables": {key: markdown}, "results": ..., "steps": {model: steps}, "timings_s": ...}``.

    Raises:
        ValueError: An unknown table key.
    """
    from bevtraj.data.sources.base import make_source
    from bevtraj.train.config import load_config

    chosen = list(tables or TABLES)
    unknown = [k for k in chosen if k not in TABLES]
    if unknown:
        raise ValueError(f"unknown table(s) {unknown}; choose from {', '.join(TABLES)}")
    out = Path(out)
    needs = required(chosen)
    base = [
        f"data.root={out / 'world'}",
        f"train.out_dir={out / 'runs' / f'{budget.name}-seed{seed}'}",
        f"train.progress_bar={str(progress).lower()}",
        "train.resume=last",
        *budget.overrides(seed),
        *overrides,
    ]
    order = sorted(needs, key=list(VARIANTS).index)
    # Every config is built (and so checked) before any work starts.
    configs = {k: load_config(CONFIG, _variant_overrides(base, k)) for k in order if VARIANTS[k].trained}
    run_root = out / "runs" / f"{budget.name}-seed{seed}"
    sensor_models, frozen = sensor_stage(configs, overrides, run_root)
    if frozen:
        configs.update({k: load_config(CONFIG, _variant_overrides(base, k, frozen)) for k in sensor_models})

    timings: dict[str, float] = {}
    clock = time.monotonic()
    reference = load_config(CONFIG, [*base, "train.name=bevtraj"])
    data = reference.data
    source = make_source(data.source, root=data.root, **dict(data.options))
    for split in (data.train_split, data.val_split):
        source.prepare(split)
    timings["world"] = round(time.monotonic() - clock, 1)
    if frozen:
        clock = time.monotonic()
        checkpoint = pretrain_checkpoint(run_root)
        if not checkpoint.is_file():
            pretrain_sensor_encoder(configs[sensor_models[0]], checkpoint, DEFAULT_PRETRAIN, progress)
        timings["sensor_pretrain"] = round(time.monotonic() - clock, 1)

    results = Results()
    steps: dict[str, int] = {}
    for key in order:
        variant = VARIANTS[key]
        start = time.monotonic()
        predictor, num_modes, steps[key] = _predictor(key, configs.get(key))
        results.num_modes[key] = num_modes
        what = needs[key]
        if WINDOW in what:
            results.window[key] = _window(predictor, source, data.val_split, progress)
        if what & {SCENE, OCCUPANCY}:
            results.scene[key] = _scene(predictor, source, data.val_split, what, seed, progress)
        timings[key] = round(time.monotonic() - start, 1)
        print(f"[tables] {variant.label}: done in {timings[key]:.0f} s", flush=True)

    line = command or _command(out, budget, seed, overrides, tables)
    provenance = f"`{line}` · {budget.describe()} · seed {seed}"
    rendered = {key: render(TABLES[key], results, provenance) for key in chosen}
    out.mkdir(parents=True, exist_ok=True)
    for key, text in rendered.items():
        (out / table_files(key)).write_text(text + "\n")
    header = [
        f"# BEVTraj's tables on the embedded world ({budget.name} budget)",
        "",
        f"{budget.describe()}; {budget.purpose}. Table VII (decoder runtime): benchmarks/decoder_runtime.py.",
    ]
    if frozen:
        header += [
            "",
            f"The BEVTraj variants that read sensors ({', '.join(sensor_models)}) train on top of one "
            f"sensor encoder pre-trained for {DEFAULT_PRETRAIN.describe()} on the "
            "train frames and kept fixed (train.freeze_sensor=true), as `bevtraj demo` does.",
        ]
    (out / "tables.md").write_text("\n\n".join(["\n".join(header), *rendered.values()]) + "\n")
    payload = {
        "budget": budget.name,
        "seed": seed,
        "command": line,
        "steps": steps,
        "timings_s": timings,
        "num_modes": results.num_modes,
        "window": results.window,
        "scene": results.scene,
    }
    (out / "results.json").write_text(json.dumps(payload, indent=2) + "\n")
    print(f"[tables] wrote {out / 'tables.md'}, {len(rendered)} table files and {out / 'results.json'}")
    return {"tables": rendered, "results": results, "steps": steps, "timings_s": timings}


_SENSOR_STAGE_KEYS = frozenset({"train.sensor_init", "train.freeze_sensor"})


def sensor_stage(
    configs: dict[str, Any], overrides: Sequence[str], run_root: Path
) -> tuple[list[str], list[str]]:
    """(models that read sensors, the overrides that put them on the shared frozen pre-trained encoder).

    No overrides when no model reads sensors, or when the caller's ``overrides`` set
    ``train.sensor_init`` / ``train.freeze_sensor`` (a value the caller set is never replaced).
    """
    models = [k for k, cfg in configs.items() if cfg.uses_sensors]
    if not models or any(o.split("=", 1)[0].strip() in _SENSOR_STAGE_KEYS for o in overrides):
        return models, []
    return models, frozen_sensor_overrides(pretrain_checkpoint(run_root))


def _variant_overrides(base: list[str], key: str, extra: Sequence[str] = ()) -> list[str]:
    return [*base, *VARIANTS[key].overrides, *extra, f"train.name={key}"]


def _predictor(key: str, cfg: Any) -> tuple[Any, int, int]:
    """(predictor, K, optimizer steps): an untrained baseline, or the model trained at the budget."""
    from bevtraj.baselines import CTRV, ConstantVelocity
    from bevtraj.train.checkpoint import CheckpointError
    from bevtraj.train.predictor import CheckpointPredictor
    from bevtraj.train.trainer import fit

    variant = VARIANTS[key]
    if variant.baseline == "cv":
        return ConstantVelocity(), 1, 0
    if variant.baseline == "ctrv":
        return CTRV(), 1, 0
    print(f"\n[tables] training {variant.label} ({cfg.train.max_steps} steps)", flush=True)
    result = fit(cfg)
    if result.last_checkpoint is None:
        raise CheckpointError(f"training {variant.label} wrote no checkpoint under {result.run_dir}")
    predictor = CheckpointPredictor(result.last_checkpoint)
    return predictor, predictor.config.model.num_modes, predictor.global_step


def _window(predictor: Any, source: Any, split: str, progress: bool) -> dict[str, Any]:
    from bevtraj.eval.evaluate import evaluate

    return evaluate(predictor, source, split, protocols=("paper",), progress=progress, ego_targets=True)


def _scene(
    predictor: Any, source: Any, split: str, what: set[str], seed: int, progress: bool
) -> dict[str, Any]:
    from bevtraj.eval.scene_eval import evaluate_scenes
    from bevtraj.sim.tracking import TrackingErrorModel

    protocols = tuple(p for p in (SCENE, OCCUPANCY) if p in what)
    return evaluate_scenes(
        predictor, source, split, protocols, tracking=TrackingErrorModel(seed=seed), progress=progress
    )


def _command(
    out: Path, budget: Budget, seed: int, overrides: Sequence[str], tables: Sequence[str] | None
) -> str:
    parts = ["bevtraj", "tables", "--out", str(out), "--budget", budget.name, "--seed", str(seed)]
    if tables:
        parts += ["--tables", ",".join(tables)]
    return shlex.join([*parts, *overrides])
