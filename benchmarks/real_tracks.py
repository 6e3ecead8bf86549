"""Learned models on real tracks: nuScenes-mini (ScenarioNet), trained on mini_train, scored on mini_val.

Trains the trajectory-only BEVTraj (``model.use_bev=false``), the plain MLP (``architecture=mlp``) and
the HD-map baseline (``architecture=hdmap``, map within +-50 m of the ego) on the ScenarioNet
nuScenes-mini ``mini_train`` vehicle windows, and the same three on the embedded world (the demo
world's train split: sim-to-real transfer), then scores all six beside constant velocity, CTRV and
lane following on ``mini_val``: on all vehicles and on the moving subset (``min_moving_distance=6``),
with the paper's columns and the official nuScenes metrics (``bevtraj.eval.evaluate``, the machinery
of ``bevtraj evaluate``). Every budget is a number of optimizer steps; the last checkpoint of each run
is scored (mini_val is never used to pick one). Prints the sample counts, the table (also
``results.md`` / ``results.json`` under ``--out``) and the target check: the best learned model's
minFDE10 <= 0.85x constant velocity on the moving subset.

nuScenes-mini is small (8 train scenes, 2 val scenes, 135 moving val windows): the numbers are
indicative only. The real data is read from ``../shared/data/real/scenarionet_nuscenes_mini`` (or
``$BEVTRAJ_REAL_DATA/scenarionet_nuscenes_mini``); without it the benchmark says so and exits 0.

    .venv/bin/python benchmarks/real_tracks.py [--out bench_out/real_tracks] [--no-sim] [key=value ...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
REAL = Path(os.environ.get("BEVTRAJ_REAL_DATA", ROOT.parent / "shared" / "data" / "real"))
SCENARIONET = REAL / "scenarionet_nuscenes_mini"

PAPER = ("minADE5", "minADE10", "minFDE1", "minFDE10", "MissRate")
NUSCENES = ("minADE_5", "minADE_10", "minFDE_1", "MissRateTopK_2_5", "MissRateTopK_2_10")
MOVING_M = 6.0
TARGET = 0.85
"""Best learned model's minFDE10 over constant velocity's, moving subset."""
MODELS = ("trajectory-only BEVTraj", "plain MLP", "HD map")


def recipe(steps: int, batch: int, warmup: int) -> list[str]:
    """The demo's recipe at ``steps`` optimizer steps of ``batch`` (validation once, at the end)."""
    return [
        f"data.batch_size={batch}",
        "data.max_val_samples=128",
        "optim.lr=1.0e-3",
        "optim.final_lr=5.0e-5",
        f"optim.warmup_steps={min(warmup, max(steps // 10, 1))}",
        f"optim.schedule_steps={steps}",
        "train.max_epochs=-1",
        f"train.max_steps={steps}",
        f"train.val_every_n_steps={steps}",
        "train.num_sanity_val_steps=0",
        "train.progress_bar=false",
        "train.overwrite=true",
    ]


def model_overrides(args: argparse.Namespace) -> dict[str, list[str]]:
    """Per model: architecture switch and its budget."""
    return {
        "trajectory-only BEVTraj": ["model.use_bev=false", *recipe(args.bevtraj_steps, 16, 30)],
        "plain MLP": ["architecture=mlp", *recipe(args.mlp_steps, 32, 50)],
        "HD map": [
            "architecture=hdmap",
            f"hdmap.map_range_m={args.map_range}",
            *recipe(args.hdmap_steps, 32, 50),
        ],
    }


def real_configs(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """The three training configs on nuScenes-mini mini_train (the tiny sizes, no sensors)."""
    from bevtraj.train.config import load_config

    data = [
        "data.source=scenarionet",
        f"data.root={SCENARIONET}",
        "data.train_split=mini_train",
        "data.val_split=mini_val",
        "data.sensors=false",
        "data.cache_size=16",
        "data.memoize_samples=true",
        f"train.out_dir={out / 'runs_real'}",
    ]
    return {
        label: load_config("tiny", [*data, *extra, f"train.name={_slug(label)}", *args.overrides])
        for label, extra in model_overrides(args).items()
    }


def sim_configs(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """The same three on the embedded world's train split (the demo world; a small val split)."""
    from bevtraj.train.config import load_config

    data = [
        f"data.root={args.world or out / 'world'}",
        f"data.options.num_scenes.val={args.sim_val_scenes}",
        "data.group_by_frame=false",
        "data.sensors=false",
        f"train.out_dir={out / 'runs_sim'}",
    ]
    return {
        label: load_config("demo", [*data, *extra, f"train.name={_slug(label)}", *args.overrides])
        for label, extra in model_overrides(args).items()
    }


def train_all(configs: dict[str, Any], where: str) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Train every config; returns the predictors of the last checkpoints and the budgets."""
    from bevtraj.train.checkpoint import CheckpointError
    from bevtraj.train.predictor import CheckpointPredictor
    from bevtraj.train.trainer import fit

    predictors, budgets = {}, {}
    for label, cfg in configs.items():
        steps, batch = cfg.train.max_steps, cfg.data.batch_size
        print(f"== training {label} on {where} ({steps} steps of {batch}) ==", flush=True)
        start = time.monotonic()
        result = fit(cfg)
        seconds = time.monotonic() - start
        last = result.last_checkpoint or result.best_checkpoint
        if last is None:
            raise CheckpointError(f"training {label} on {where} wrote no checkpoint under {result.run_dir}")
        datamodule = getattr(result.module.trainer, "datamodule", None)
        windows = len(datamodule.dataset("train")) if datamodule is not None else -1
        predictors[label] = CheckpointPredictor(last)
        budgets[label] = {
            "steps": int(result.global_step),
            "batch_size": batch,
            "train_windows": windows,
            "seconds": round(seconds, 1),
        }
        print(f"== {label} on {where}: {result.global_step} steps in {seconds:.0f} s ==", flush=True)
    return predictors, budgets


def score(predictors: dict[str, Any], progress: bool) -> dict[str, dict[str, Any]]:
    """Every predictor on mini_val, all vehicles and the moving subset: paper + nuScenes metrics."""
    from bevtraj.data.sources.base import make_source
    from bevtraj.eval.evaluate import evaluate

    subsets = {"all": {}, "moving": {"min_moving_distance": MOVING_M}}
    out: dict[str, dict[str, Any]] = {}
    scenes: dict[str, Any] = {}  # the 2 val scenes, read (and their maps cut) once for every run
    for subset, options in subsets.items():
        source = make_source("scenarionet", SCENARIONET, **options)
        read = source.load_scene

        def load_scene(name: str, read: Any = read) -> Any:
            if name not in scenes:
                scenes[name] = read(name)
            return scenes[name]

        source.load_scene = load_scene  # type: ignore[method-assign]
        for label, predictor in predictors.items():
            config = getattr(predictor, "config", None)
            max_agents = config.data.max_agents if config is not None else 16
            res = evaluate(
                predictor,
                source,
                "mini_val",
                protocols=("paper", "nuscenes"),
                batch_size=64,
                progress=progress,
                max_agents=max_agents,
            )
            row = {
                **res["protocols"]["paper"],
                **res["protocols"]["nuscenes"],
                "num_scored": res["num_scored"],
            }
            stats = getattr(predictor, "stats", None)
            if stats:
                row["predictor_stats"] = dict(stats)
            out.setdefault(subset, {})[label] = row
            print(
                f"   scored {label} on {subset}: minFDE10 {row['minFDE10']:.3f} ({res['num_scored']})",
                flush=True,
            )
    return out


def table(scores: dict[str, dict[str, Any]]) -> str:
    """Markdown: one row per (subset, model), the paper's and the nuScenes columns."""
    cols = [*PAPER, *(f"nuScenes {c}" for c in NUSCENES)]
    lines = ["| subset | model | " + " | ".join(cols) + " |", "|---|---|" + "---:|" * len(cols)]
    for subset, rows in scores.items():
        first = True
        for label, m in rows.items():
            name = f"{subset} ({m['num_scored']} windows)" if first else ""
            first = False
            values = [m[c] for c in PAPER] + [m[c] for c in NUSCENES]
            lines.append(f"| {name} | {label} | " + " | ".join(f"{v:.3f}" for v in values) + " |")
    return "\n".join(lines)


def target_check(scores: dict[str, dict[str, Any]]) -> str:
    """The best learned model's minFDE10 against constant velocity's, on the moving subset."""
    moving = scores["moving"]
    learned = {k: v for k, v in moving.items() if any(k.startswith(m) for m in MODELS)}
    best = min(learned, key=lambda k: learned[k]["minFDE10"])
    ratio = learned[best]["minFDE10"] / moving["constant velocity"]["minFDE10"]
    verdict = "met" if ratio <= TARGET else "NOT met"
    cv = moving["constant velocity"]["minFDE10"]
    return (
        f"target: best learned model on the moving subset is {best}, minFDE10 "
        f"{learned[best]['minFDE10']:.3f} = {ratio:.3f}x constant velocity ({cv:.3f}); "
        f"target <= {TARGET:.2f}x: {verdict}"
    )


def _budget(label: str, b: dict[str, Any]) -> str:
    windows = b["train_windows"]
    return f"{label}: {b['steps']} steps x {b['batch_size']} on {windows} windows ({b['seconds']:.0f} s)"


def _slug(label: str) -> str:
    return label.lower().replace(" ", "_").replace("-", "_")


def parse(argv: Sequence[str] | None) -> argparse.Namespace:
    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=formatter)
    parser.add_argument("--out", type=Path, default=Path("bench_out/real_tracks"))
    parser.add_argument(
        "--bevtraj-steps", type=int, default=450, help="trajectory-only BEVTraj steps (of 16)"
    )
    parser.add_argument("--mlp-steps", type=int, default=1500, help="plain MLP steps (of 32)")
    parser.add_argument("--hdmap-steps", type=int, default=600, help="HD-map baseline steps (of 32)")
    parser.add_argument("--map-range", type=float, default=50.0, help="HD-map range (m; inf: the full map)")
    parser.add_argument(
        "--world",
        type=Path,
        default=None,
        help="embedded-world cache to reuse (default: OUT/world, generated)",
    )
    parser.add_argument("--sim-val-scenes", type=int, default=8, help="embedded world val scenes")
    parser.add_argument("--no-sim", action="store_true", help="skip the models trained on the embedded world")
    parser.add_argument("--progress", action="store_true", help="show the evaluation progress bars")
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="extra overrides (every model)")
    args = parser.parse_args(argv)
    for name in ("bevtraj_steps", "mlp_steps", "hdmap_steps", "sim_val_scenes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    if not args.map_range > 0:
        parser.error("--map-range must be > 0")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse(argv)
    if not SCENARIONET.is_dir():
        print(f"real_tracks: skipped, no ScenarioNet nuScenes-mini at {SCENARIONET} (set BEVTRAJ_REAL_DATA)")
        return 0
    import torch

    from bevtraj.errors import InputError

    torch.set_num_threads(1)  # one thread: the same seed gives the same numbers on the same kind of CPU
    try:
        return run(args)
    except InputError as err:  # bad options or data: one line, as the command line does
        print(f"real_tracks: error: {err}", file=sys.stderr)
        return 2


def run(args: argparse.Namespace) -> int:
    """Check every config, train, score, report (see the module docstring)."""
    from bevtraj.baselines import CTRV, ConstantVelocity, LaneFollowing

    out = args.out
    configs = {"nuScenes-mini mini_train": real_configs(args, out)}  # all checked before any work
    if not args.no_sim:
        configs["embedded world"] = sim_configs(args, out)
    start = time.monotonic()
    predictors: dict[str, Any] = {
        "constant velocity": ConstantVelocity(),
        "CTRV": CTRV(),
        "lane following": LaneFollowing(),
    }
    budgets: dict[str, dict[str, Any]] = {}
    for where, group in configs.items():
        if where == "embedded world":
            world = next(iter(group.values())).data
            from bevtraj.data.sources.base import make_source

            source = make_source(world.source, root=world.root, **dict(world.options))
            for split in (world.train_split, world.val_split):
                getattr(source, "ensure", lambda s: None)(split)
        trained, spent = train_all(group, where)
        suffix = "" if where.startswith("nuScenes") else " (trained on the embedded world)"
        predictors.update({label + suffix: p for label, p in trained.items()})
        budgets.update({label + suffix: b for label, b in spent.items()})
    train_seconds = time.monotonic() - start
    scores = score(predictors, args.progress)
    total = time.monotonic() - start
    check = target_check(scores)
    report = "\n".join(
        [
            "## Learned models on real tracks: nuScenes-mini mini_val (ScenarioNet)",
            "",
            table(scores),
            "",
            "training: " + "; ".join(_budget(k, v) for k, v in budgets.items()),
            check,
            f"time: training {train_seconds:.0f} s, scoring {total - train_seconds:.0f} s, "
            f"total {total:.0f} s",
        ]
    )
    print("\n" + report)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.md").write_text(report + "\n")
    payload = {"scores": scores, "budgets": budgets, "target": check, "seconds": round(total, 1)}
    (out / "results.json").write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out / 'results.md'} and {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
