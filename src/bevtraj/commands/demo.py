"""``bevtraj demo``: the whole product on the embedded world, in about 15 minutes on two CPU cores.

1. generates the world's train and val splits (cached under ``--out``; reused when present),
2. trains the ``tiny`` BEVTraj and the trajectory-only variant (same model with ``use_bev=False``,
   the same recipe) under the time budget of the ``demo`` config (``train.max_time`` each),
3. scores both and constant velocity on the held-out val split (the paper's columns),
4. writes the table (results.md / results.json) and PNGs of predictions over the BEV.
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

PAPER_COLUMNS: tuple[str, ...] = ("minADE5", "minADE10", "minFDE1", "minFDE10", "MissRate")


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "demo",
        help="generate the embedded world, train tiny BEVTraj + trajectory-only, compare, plot (~15 min CPU)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--out", type=Path, default=Path("demo_out"), help="output folder (default demo_out/)"
    )
    parser.add_argument(
        "--config", default="demo", help="training config (default: the packaged demo config)"
    )
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="overrides of the training config")
    parser.add_argument("--plots", type=int, default=6, metavar="N", help="prediction PNGs to write")
    parser.add_argument("--no-progress", action="store_true", help="hide progress bars")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from bevtraj.train.checkpoint import CheckpointError
    from bevtraj.train.config import ConfigError

    try:
        run_comparison(args.out, args.config, args.overrides, args.plots, not args.no_progress)
        return 0
    except (ConfigError, CheckpointError) as err:
        print(f"bevtraj demo: error: {err}", file=sys.stderr)
        return 2


def run_comparison(
    out: Path, config: str = "demo", overrides: Sequence[str] = (), plots: int = 6, progress: bool = True
) -> dict[str, Any]:
    """Generate the world, train BEVTraj and trajectory-only, score them and CV, plot, report.

    Args:
        out: Output folder (world cache, runs, plots, results.md / results.json).
        config: Training config name or YAML path.
        overrides: ``key=value`` overrides of the training config (both models).
        plots: Number of prediction PNGs.
        progress: Show progress bars.

    Returns:
        The results.json payload (scores per model with the paper's columns, steps, timings).
    """
    import torch

    from bevtraj.baselines import ConstantVelocity
    from bevtraj.data.sources.base import make_source
    from bevtraj.eval.evaluate import evaluate
    from bevtraj.train.checkpoint import CheckpointError
    from bevtraj.train.config import load_config
    from bevtraj.train.predictor import CheckpointPredictor
    from bevtraj.train.trainer import fit

    torch.set_num_threads(max(1, os.cpu_count() or 1))
    out = Path(out)
    base = [
        f"data.root={out / 'world'}",
        f"train.out_dir={out / 'runs'}",
        f"train.progress_bar={str(progress).lower()}",
        "train.overwrite=true",  # a demo re-run retrains its own runs (training refuses that otherwise)
        *overrides,
    ]
    cfg_bev = load_config(config, [*base, "train.name=bevtraj"])
    cfg_traj = load_config(config, [*base, "train.name=trajectory_only", "model.use_bev=false"])
    clock = _Clock()

    data = cfg_bev.data
    source = make_source(data.source, root=data.root, **dict(data.options))
    for split in (data.train_split, data.val_split):
        ensure = getattr(source, "ensure", None)
        if ensure is not None:
            ensure(split)
    clock.lap("world generation")

    runs: dict[str, Any] = {}
    for label, cfg in (("BEVTraj", cfg_bev), ("trajectory-only", cfg_traj)):
        print(f"\n== training {label} (budget {cfg.train.max_time or 'none'}) ==", flush=True)
        result = fit(cfg)
        runs[label] = result
        clock.lap(f"training {label}")

    predictors: dict[str, Any] = {"constant velocity": ConstantVelocity()}
    for label, result in runs.items():
        ckpt = result.best_checkpoint or result.last_checkpoint
        if ckpt is None:
            raise CheckpointError(f"training {label} wrote no checkpoint under {result.run_dir}")
        predictors[label] = CheckpointPredictor(ckpt)
    scores: dict[str, dict[str, float]] = {}
    for label, predictor in predictors.items():
        res = evaluate(
            predictor, source, data.val_split, protocols=("paper",), batch_size=32, progress=progress
        )
        scores[label] = res["protocols"]["paper"]
        scores[label]["num_scored"] = res["num_scored"]
    clock.lap("evaluation")

    pngs = _plots(predictors, source, data.val_split, out / "plots", plots, cfg_bev.model.bev_range_m)
    clock.lap("plots")

    table = results_table(scores)
    steps = {label: r.global_step for label, r in runs.items()}
    report = _report(table, scores, steps, clock)
    print("\n" + report)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.md").write_text(report + "\n")
    payload = {"scores": scores, "steps": steps, "timings_s": clock.laps, "plots": [str(p) for p in pngs]}
    (out / "results.json").write_text(json.dumps(payload, indent=2) + "\n")
    print(f"\nwrote {out / 'results.md'}, {out / 'results.json'} and {len(pngs)} PNGs in {out / 'plots'}")
    return payload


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


def _report(table: str, scores: dict[str, dict[str, float]], steps: dict[str, int], clock: _Clock) -> str:
    lines = ["## bevtraj demo: embedded world, held-out val split", "", table, ""]
    bev = scores.get("BEVTraj")
    if bev is not None:
        for other in ("trajectory-only", "constant velocity"):
            ref = scores.get(other)
            if ref and ref["minFDE10"] > 0:
                change = 100.0 * (1.0 - bev["minFDE10"] / ref["minFDE10"])
                side = "below" if change >= 0 else "above"
                lines.append(
                    f"BEVTraj minFDE10 is {abs(change):.1f} % {side} {other}'s; "
                    f"MissRate {bev['MissRate']:.3f} vs {ref['MissRate']:.3f}"
                )
    lines.append("optimizer steps: " + ", ".join(f"{k} {v}" for k, v in steps.items()))
    lines.append(
        "time: " + ", ".join(f"{k} {v:.0f} s" for k, v in clock.laps.items()) + f"; total {clock.total:.0f} s"
    )
    return "\n".join(lines)


def _plots(
    predictors: dict[str, Any], source: Any, split: str, folder: Path, count: int, range_m: float
) -> list[Path]:
    """PNGs of the val windows spread over the split: every model side by side."""
    import numpy as np

    from bevtraj.data.collate import collate_samples
    from bevtraj.data.dataset import WindowDataset
    from bevtraj.viz.predictions import plot_many

    if count <= 0:
        return []
    ds = WindowDataset(source, split, sensors=True)
    picks = np.unique(np.linspace(0, len(ds) - 1, count).round().astype(int)).tolist()
    batch = collate_samples([ds[i] for i in picks])
    preds = {name: p.predict(batch) for name, p in predictors.items() if name != "constant velocity"}
    return plot_many(batch, preds, folder, list(range(len(picks))), range_m=range_m)
