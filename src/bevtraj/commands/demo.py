"""``bevtraj demo``: the whole product on the embedded world, in about 15 minutes on two CPU cores.

1. generates the world's train and val splits (cached under ``--out``; reused when present),
2. pre-trains the sensor encoder on BEV map segmentation (the paper's first stage),
3. trains, each for a fixed number of optimizer steps (the same seed gives the same table on the
   same kind of CPU; another CPU's float kernels round differently, see the README): the plain
   MLP (``mlp`` config), the HD-map baseline (``hdmap`` config: map within +-50 m of the ego),
   the trajectory-only BEVTraj and BEVTraj (LiDAR + cameras, the pre-trained encoder kept fixed),
   the two BEVTraj variants with the same recipe,
4. scores them beside constant velocity and CTRV on the held-out val split (the paper's columns),
5. writes the table (results.md / results.json), the learning curves (learning_curves.csv / .png),
   PNGs of predictions over the BEV and the pictures that explain BEVTraj on one val scene step
   (``explain_window`` / ``_worlds`` / ``_channels.png``: sampling locations, joint worlds, BEV channels).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Final

from bevtraj.checks import int_at_least
from bevtraj.train.sensor_stage import (
    DEFAULT_PRETRAIN,
    PretrainPlan,
    frozen_sensor_overrides,
    pretrain_checkpoint,
    pretrain_sensor_encoder,
)

WALL_BUDGET_S: Final = 15 * 60
"""The time the demo is sized for on two idle CPU cores; only warned about (budgets are steps)."""
PAPER_COLUMNS: tuple[str, ...] = ("minADE5", "minADE10", "minFDE1", "minFDE10", "MissRate")


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "demo",
        help="generate the embedded world, train BEVTraj + baselines, compare, plot (~15 min CPU)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--out", type=Path, default=Path("demo_out"), help="output folder (default demo_out/)"
    )
    parser.add_argument(
        "--config", default="demo", help="BEVTraj training config (default: the packaged demo config)"
    )
    parser.add_argument(
        "--mlp-config", default="mlp", help="MLP baseline training config (default: the packaged mlp)"
    )
    parser.add_argument(
        "--hdmap-config",
        default="hdmap",
        help="HD-map baseline training config (default: the packaged hdmap); 'none' drops that row",
    )
    parser.add_argument(
        "overrides", nargs="*", metavar="key=value", help="overrides of the training configs (every model)"
    )
    parser.add_argument(
        "--plots", type=int_at_least(0), default=6, metavar="N", help="prediction PNGs to write"
    )
    add_pretrain_epochs_argument(parser)
    parser.add_argument("--no-progress", action="store_true", help="hide progress bars")
    parser.set_defaults(func=run)
    return parser


def add_pretrain_epochs_argument(parser: argparse.ArgumentParser) -> None:
    """``--pretrain-epochs N`` (>= 1; default the demo's plan), read by :func:`pretrain_plan`."""
    parser.add_argument(
        "--pretrain-epochs",
        type=int_at_least(1),
        default=DEFAULT_PRETRAIN.epochs,
        metavar="N",
        help=f"sensor pre-training epochs (default {DEFAULT_PRETRAIN.epochs}, the demo's)",
    )


def pretrain_plan(args: argparse.Namespace) -> PretrainPlan:
    """The demo's pre-training plan with ``--pretrain-epochs`` applied."""
    return replace(DEFAULT_PRETRAIN, epochs=args.pretrain_epochs)


def run(args: argparse.Namespace) -> int:
    from bevtraj.data.schema import DataError
    from bevtraj.train.checkpoint import CheckpointError
    from bevtraj.train.config import ConfigError

    try:
        run_comparison(
            args.out,
            args.config,
            args.overrides,
            args.plots,
            not args.no_progress,
            mlp_config=args.mlp_config,
            hdmap_config=None if args.hdmap_config == "none" else args.hdmap_config,
            pretrain=pretrain_plan(args),
        )
        return 0
    except (ConfigError, CheckpointError, DataError) as err:
        print(f"bevtraj demo: error: {err}", file=sys.stderr)
        return 2


def run_comparison(
    out: Path,
    config: str = "demo",
    overrides: Sequence[str] = (),
    plots: int = 6,
    progress: bool = True,
    *,
    mlp_config: str = "mlp",
    hdmap_config: str | None = "hdmap",
    pretrain: PretrainPlan = DEFAULT_PRETRAIN,
    upper_bound: bool = False,
    bevtraj_overrides: Sequence[str] = (),
    mlp_overrides: Sequence[str] = (),
    hdmap_overrides: Sequence[str] = (),
    wall_budget_s: float = WALL_BUDGET_S,
    sensor_lane: Sequence[str] = (),
) -> dict[str, Any]:
    """Generate the world, pre-train the sensor encoder, train every model, score, plot, report.

    Args:
        out: Output folder (world cache, runs, plots, results.md / results.json, learning curves).
        config: BEVTraj training config name or YAML path (both BEVTraj variants).
        overrides: ``key=value`` overrides of every training config.
        plots: Number of prediction PNGs.
        progress: Show progress bars.
        mlp_config: The MLP baseline's training config.
        hdmap_config: The HD-map baseline's training config (the "HD map (50 m)" row: map within
            +-50 m of the ego), or None for no HD-map row.
        pretrain: The sensor-encoder pre-training plan.
        upper_bound: Also train BEVTraj on the ground-truth label raster (``sensor.mode=labels``).
        bevtraj_overrides: Overrides of the BEVTraj configs only (both variants, the upper bound).
        mlp_overrides: Overrides of the MLP config only.
        hdmap_overrides: Overrides of the HD-map config only.
        wall_budget_s: The time the run is sized for; a longer run ends its report with a warning.
        sensor_lane: Labels of runs without sensors (e.g. ``"HD map (50 m)"``) to train in the
            sensor lane after BEVTraj instead of in the second lane: a way to balance the two
            lanes when the second one is the longer (the numbers do not change).

    Returns:
        The results.json payload (scores per model with the paper's columns, steps, timings).
    """
    if not wall_budget_s > 0:
        raise ValueError(f"run_comparison: wall_budget_s must be > 0 seconds, got {wall_budget_s}")
    import torch

    from bevtraj.baselines import CTRV, ConstantVelocity
    from bevtraj.data.sources.base import make_source, source_options
    from bevtraj.train.config import load_config

    # One thread per training run whatever the core count (the same seed gives the same numbers on
    # the same kind of CPU, however many cores it has); the runs without sensors train in a
    # second process beside the sensor lane.
    torch.set_num_threads(1)
    parallel = (os.cpu_count() or 1) >= 2
    out = Path(out)
    base = [
        f"data.root={out / 'world'}",
        f"train.out_dir={out / 'runs'}",
        f"train.progress_bar={str(progress).lower()}",
        "train.overwrite=true",  # a demo re-run retrains its own runs (training refuses that otherwise)
        *overrides,
    ]
    sensor_ckpt = pretrain_checkpoint(out)
    # Every config is built (and so checked) before any work starts.
    quiet = ["train.progress_bar=false"] if parallel else []  # one progress bar on screen: the sensor lane's
    configs = {
        "MLP": load_config(mlp_config, [*base, *mlp_overrides, "train.name=mlp", *quiet]),
        **_hdmap_row(hdmap_config, [*base, *hdmap_overrides, "train.name=hdmap", *quiet]),
        "trajectory-only": load_config(
            config,
            [*base, *bevtraj_overrides, "train.name=trajectory_only", "model.use_bev=false", *quiet],
        ),
        "BEVTraj": load_config(
            config,
            [
                *base,
                *bevtraj_overrides,
                "train.name=bevtraj",
                *frozen_sensor_overrides(sensor_ckpt),
            ],
        ),
    }
    if upper_bound:
        configs["BEVTraj (label raster)"] = load_config(
            config, [*base, *bevtraj_overrides, "train.name=bevtraj_labels", "sensor.mode=labels", *quiet]
        )
    unknown = sorted(set(sensor_lane) - {k for k, v in configs.items() if not v.uses_sensors})
    if unknown:
        raise ValueError(f"run_comparison: sensor_lane names no run without sensors: {unknown}")
    cfg_bev = configs["BEVTraj"]
    clock = _Clock()

    data = cfg_bev.data
    options = dict(data.options)
    if "progress" in source_options(data.source):  # --no-progress also hides the world generation's bar
        options.setdefault("progress", progress)
    source = make_source(data.source, root=data.root, **options)
    for split in (data.train_split, data.val_split):
        ensure = getattr(source, "ensure", None)
        if ensure is not None:
            ensure(split)
    clock.lap("world generation")

    without_sensors = [(k, v) for k, v in configs.items() if not v.uses_sensors and k not in sensor_lane]
    with_sensors = [(k, v) for k, v in configs.items() if v.uses_sensors]
    with_sensors += [(k, v) for k, v in configs.items() if k in sensor_lane]  # after BEVTraj
    job = ScoreJob(data.source, str(data.root), dict(data.options), data.val_split, data.max_agents)
    runs: dict[str, RunSummary] = {}
    scores: dict[str, dict[str, float]] = {}
    # The second lane also scores its runs and the two kinematic baselines in its slack, so the
    # sensor lane's tail scores BEVTraj only (the same numbers: scoring is deterministic), while the
    # second process, idle by then, draws the pictures.
    pictures = PictureJob(job, out / "plots", plots, cfg_bev.model.bev_range_m)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        lane = pool.submit(train_and_score, without_sensors, job) if parallel else None
        if lane is None:
            lane_runs, lane_scores = train_and_score(without_sensors, job, progress)
            runs.update(lane_runs)
            scores.update(lane_scores)
        seg = pretrain_sensor_encoder(cfg_bev, sensor_ckpt, pretrain, progress)
        clock.lap("sensor pre-training")
        runs.update(train_runs(with_sensors))
        if lane is not None:
            lane_runs, lane_scores = lane.result()
            runs.update(lane_runs)
            scores.update(lane_scores)
        runs = {label: runs[label] for label in configs}
        clock.lap("training (" + ", ".join(f"{k} {r.seconds:.0f} s" for k, r in runs.items()) + ")")
        drawn = pool.submit(pictures.draw, runs) if parallel else None

        predictors: dict[str, Any] = {"constant velocity": ConstantVelocity(), "CTRV": CTRV()}
        predictors.update(checkpoint_predictors(runs))
        scores.update(job.score({k: v for k, v in predictors.items() if k not in scores}, progress, source))
        scores = {label: scores[label] for label in predictors}
        clock.lap("evaluation (BEVTraj; the other rows in the second lane)")

        curves = _learning_curves(runs, out, scores)
        pngs = drawn.result() if drawn is not None else pictures.draw(runs, source)
    clock.lap("plots")

    budgets = {
        label: {"steps": r.global_step, "batch_size": configs[label].data.batch_size}
        for label, r in runs.items()
    }
    table = results_table(scores)
    report = _report(table, scores, budgets, seg, clock, wall_budget_s)
    print("\n" + report)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.md").write_text(report + "\n")
    payload = {
        "scores": scores,
        "budgets": budgets,
        "sensor_pretrain": seg,
        "timings_s": clock.laps,
        "learning_curves": curves,
        "plots": [str(p) for p in pngs],
    }
    (out / "results.json").write_text(json.dumps(payload, indent=2) + "\n")
    print(f"\nwrote {out / 'results.md'}, {out / 'results.json'} and {len(pngs)} PNGs in {out / 'plots'}")
    return payload


def _hdmap_row(config: str | None, overrides: list[str]) -> dict[str, Any]:
    """``{"HD map (50 m)": its config}`` (the label states the map range), or {} without a config."""
    from bevtraj.train.config import load_config

    if config is None:
        return {}
    cfg = load_config(config, overrides)
    reach = cfg.hdmap.map_range_m
    return {f"HD map ({reach:g} m)" if math.isfinite(reach) else "HD map (full map)": cfg}


@dataclass(frozen=True)
class RunSummary:
    """What the demo keeps of a training run (picklable: it crosses from the second process)."""

    run_dir: Path
    last_checkpoint: Path | None
    global_step: int
    seconds: float


@dataclass(frozen=True)
class ScoreJob:
    """Where and how the demo scores (picklable: the second lane scores its own runs)."""

    source: str
    root: str
    options: dict[str, Any]
    split: str
    max_agents: int

    def score(
        self, predictors: dict[str, Any], progress: bool = False, source: Any = None
    ) -> dict[str, dict[str, float]]:
        """The paper's columns and the scored count of every predictor on the split; ``source`` is
        the world already open in this process (None: open it here)."""
        from bevtraj.data.sources.base import make_source
        from bevtraj.eval.evaluate import evaluate

        if source is None:
            source = make_source(self.source, root=self.root, **self.options)
        scores: dict[str, dict[str, float]] = {}
        for label, predictor in predictors.items():
            res = evaluate(
                predictor,
                source,
                self.split,
                protocols=("paper",),
                batch_size=32,
                progress=progress,
                max_agents=self.max_agents,
            )
            scores[label] = {**res["protocols"]["paper"], "num_scored": res["num_scored"]}
        return scores


@dataclass(frozen=True)
class PictureJob:
    """The demo's pictures (picklable: the second process draws them while BEVTraj is scored)."""

    world: ScoreJob
    folder: Path
    count: int
    range_m: float

    def draw(self, runs: dict[str, RunSummary], source: Any = None) -> list[Path]:
        """Every learned model side by side on ``count`` val windows, then the pictures that explain
        the method on the first val scene; ``source`` is the world already open (None: open it)."""
        from bevtraj.data.sources.base import make_source
        from bevtraj.viz.explain import explain_scene

        if self.count <= 0:
            return []
        w = self.world
        if source is None:
            source = make_source(w.source, root=w.root, **w.options)
        predictors = checkpoint_predictors(runs)
        pngs = _plots(predictors, source, w.split, self.folder, self.count, w.max_agents, self.range_m)
        scene = source.load_scene(source.scene_names(w.split)[0])
        label = f"tiny BEVTraj after {runs['BEVTraj'].global_step} steps"
        return pngs + explain_scene(predictors["BEVTraj"], scene, self.folder, label, prefix="explain")


def checkpoint_predictors(runs: dict[str, RunSummary]) -> dict[str, Any]:
    """Each run's last checkpoint as a predictor, in the runs' order."""
    from bevtraj.train.checkpoint import CheckpointError
    from bevtraj.train.predictor import CheckpointPredictor

    out: dict[str, Any] = {}
    for label, result in runs.items():
        if result.last_checkpoint is None:
            raise CheckpointError(f"training {label} wrote no checkpoint under {result.run_dir}")
        out[label] = CheckpointPredictor(result.last_checkpoint)
    return out


def train_and_score(
    items: Sequence[tuple[str, Any]], job: ScoreJob, progress: bool = False
) -> tuple[dict[str, RunSummary], dict[str, dict[str, float]]]:
    """Train the runs (:func:`train_runs`), then score them and the kinematic baselines."""
    from bevtraj.baselines import CTRV, ConstantVelocity

    runs = train_runs(items)
    predictors: dict[str, Any] = {"constant velocity": ConstantVelocity(), "CTRV": CTRV()}
    predictors.update(checkpoint_predictors(runs))
    return runs, job.score(predictors, progress)


def train_runs(items: Sequence[tuple[str, Any]]) -> dict[str, RunSummary]:
    """Train ``(label, ExperimentConfig)`` one after another on one thread; also runs in a spawned
    process beside the sensor lane."""
    import torch

    from bevtraj.train.trainer import fit

    torch.set_num_threads(1)
    done = {}
    for label, cfg in items:
        print(f"\n== training {label} ({cfg.train.max_steps} steps of {cfg.data.batch_size}) ==", flush=True)
        start = time.monotonic()
        result = fit(cfg)
        seconds = time.monotonic() - start
        last = result.last_checkpoint or result.best_checkpoint
        done[label] = RunSummary(Path(result.run_dir), last, int(result.global_step), seconds)
        print(f"== {label}: {result.global_step} steps in {seconds:.0f} s ==", flush=True)
    return done


class _Clock:
    def __init__(self) -> None:
        self.start = self.last = time.monotonic()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.monotonic()
        self.laps[name] = round(now - self.last, 1)
        self.last = now
        print(f"[{now - self.start:7.1f} s] {name} done in {self.laps[name]:.1f} s", flush=True)

    @property
    def total(self) -> float:
        return time.monotonic() - self.start


def results_table(scores: dict[str, dict[str, float]]) -> str:
    """Markdown table of the paper's columns, one row per model."""
    head = "| model | " + " | ".join(PAPER_COLUMNS) + " | scored |"
    rule = "|---|" + "---:|" * (len(PAPER_COLUMNS) + 1)
    rows = [
        f"| {name} | " + " | ".join(f"{m[c]:.3f}" for c in PAPER_COLUMNS) + f" | {int(m['num_scored'])} |"
        for name, m in scores.items()
    ]
    return "\n".join([head, rule, *rows])


def _ratio_lines(scores: dict[str, dict[str, float]]) -> list[str]:
    bev = scores.get("BEVTraj")
    if bev is None:
        return []
    lines = []
    for other in ("constant velocity", "MLP", "trajectory-only"):
        ref = scores.get(other)
        if not ref:
            continue
        parts = [
            f"{metric} {bev[metric] / ref[metric]:.2f}x"
            for metric in ("minFDE1", "minFDE10")
            if ref[metric] > 0 and math.isfinite(ref[metric])
        ]
        lines.append(f"BEVTraj / {other}: " + ", ".join(parts))
    best_mr = min(scores, key=lambda name: scores[name]["MissRate"])
    lines.append(f"lowest Miss Rate: {best_mr} ({scores[best_mr]['MissRate']:.3f})")
    return lines


def _report(
    table: str,
    scores: dict[str, dict[str, float]],
    budgets: dict[str, dict[str, int]],
    seg: dict[str, float],
    clock: _Clock,
    wall_budget_s: float,
) -> str:
    lines = ["## bevtraj demo: embedded world, held-out val split", "", table, "", *_ratio_lines(scores)]
    lines.append(
        "training budgets: "
        + ", ".join(f"{k} {v['steps']} steps x {v['batch_size']}" for k, v in budgets.items())
    )
    if seg:
        ious = ", ".join(f"{k} {v:.2f}" for k, v in seg.items() if k != "loss")
        lines.append(f"sensor pre-training val IoU: {ious}")
    lines.append(
        "time: " + ", ".join(f"{k} {v:.0f} s" for k, v in clock.laps.items()) + f"; total {clock.total:.0f} s"
    )
    warning = wall_clock_warning(clock.total, wall_budget_s)
    if warning:
        lines.append(warning)
    return "\n".join(lines)


def wall_clock_warning(total_s: float, budget_s: float = WALL_BUDGET_S) -> str | None:
    """A line for a run that went past the time it is sized for, else None.

    Training stops by steps, so the table is the same either way; the line says the machine was
    slower or busier than the one the budgets were sized on.
    """
    if total_s <= budget_s:
        return None
    return (
        f"warning: this run took {total_s / 60:.1f} min, more than the {budget_s / 60:.0f} min it is sized "
        "for on two idle CPU cores (the table does not depend on it: every model trains for its steps)"
    )


def _learning_curves(
    runs: dict[str, Any], out: Path, scores: dict[str, dict[str, float]]
) -> dict[str, list[dict[str, float]]]:
    """Validation minFDE1 / minFDE10 against the step of every run, as CSV and PNG."""
    from bevtraj.viz.learning_curves import plot_curves, read_curve, write_curves_csv

    curves = {}
    for label, result in runs.items():
        csv_path = Path(result.run_dir) / "csv" / "metrics.csv"
        if csv_path.is_file():
            curves[label] = read_curve(csv_path)
    if curves:
        write_curves_csv(curves, out / "learning_curves.csv")
        refs = {k: v for k, v in scores.items() if k in ("constant velocity",)}
        plot_curves(curves, out / "learning_curves.png", references=refs)
    return curves


def _plots(
    predictors: dict[str, Any],
    source: Any,
    split: str,
    folder: Path,
    count: int,
    max_agents: int,
    range_m: float,
) -> list[Path]:
    """PNGs of the val windows spread over the split: every learned model side by side."""
    import numpy as np

    from bevtraj.data.collate import collate_samples
    from bevtraj.data.dataset import WindowDataset
    from bevtraj.viz.predictions import plot_many

    if count <= 0:
        return []
    # The HD-map baseline reads vector-map crops: the pictured windows carry them when it is drawn.
    maps = [p.vector_map for p in predictors.values() if getattr(p, "vector_map", None) is not None]
    ds = WindowDataset(
        source, split, sensors=True, max_agents=max_agents, vector_map=maps[0] if maps else None
    )
    picks = np.unique(np.linspace(0, len(ds) - 1, count).round().astype(int)).tolist()
    batch = collate_samples([ds[i] for i in picks])
    preds = {name: p.predict(batch) for name, p in predictors.items() if hasattr(p, "config")}
    return plot_many(batch, preds, folder, list(range(len(picks))), range_m=range_m)
