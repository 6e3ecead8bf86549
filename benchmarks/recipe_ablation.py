"""Recipe ablation (not a test): every change from the paper as a row, at the demo's data and budget.

BEVTraj (tiny) is trained on the demo world with the ground-truth label raster as its BEV (the
recipe, not the sensor encoder, is under test, and that BEV costs no sensor work) for the demo's
step budget; each row flips one switch of the tiny preset back to the paper's choice (or tries an
alternative), and the first row is the paper's own structure and losses at the tiny sizes. Rows are
scored on the held-out val split with the paper's columns; the table goes to ``--out``/results.md
and the learning curves to learning_curves.csv / .png. A row that differs from an earlier one only
in eval-time settings (:data:`EVAL_ONLY`: the reported top mode) is not trained again: it scores
that row's checkpoint with its own setting.

    .venv/bin/python benchmarks/recipe_ablation.py [--out DIR] [--rows 0,1] [--threads 2] [key=value ...]

Two lanes on a 2-core machine (the README's run, at the demo's 450 steps of then: about 26
minutes for rows 0-13; the demo's 2,000 steps now take about four times that): ``--rows
0,1,13,2,3,4,6,14 --threads 1 --out A`` beside ``--rows 5,7,8,9,10,11,12,15,16 --threads 1 --out B``
(row 13 scores row 1's checkpoint, so it follows row 1 in its lane). Rows 14-16 were added after
that run; their measurements with the sensor BEV are in docs/training.md.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from bevtraj.commands.demo import PAPER_COLUMNS, results_table
from bevtraj.data.sources.base import make_source
from bevtraj.eval.evaluate import evaluate
from bevtraj.train.config import load_config
from bevtraj.train.predictor import CheckpointPredictor
from bevtraj.train.trainer import fit
from bevtraj.viz.learning_curves import plot_curves, read_curve, write_curves_csv

PAPER_STRUCTURE: tuple[str, ...] = (
    "model.normalize=false",
    "model.decoder.anchor=none",
    "model.decoder.goal_offset=metres",  # speed-relative offsets need goal anchoring
    "model.decoder.cumulative=false",
    "model.decoder.steps_per_token=1",
    "model.encoder.pre_encoder_layers=2",
)
"""The tiny sizes with every structural recipe switch at the paper's value."""

ROWS: dict[str, tuple[str, ...]] = {
    "paper structure and losses": (*PAPER_STRUCTURE, "loss=paper", "model.top_mode=probability"),
    "tiny (measured recipe)": (),
    "- normalize": ("model.normalize=false",),
    "- goal anchoring": ("model.decoder.anchor=none", "model.decoder.goal_offset=metres"),
    "- cumulative ITP": ("model.decoder.cumulative=false",),
    "- 2 Hz decoder tokens": ("model.decoder.steps_per_token=1",),
    "+ probabilities toward the best mode": ("model.loss.mode_target=best",),
    "- probability weight 30 (10)": ("model.loss.kl_weight=10",),
    "- smooth-L1 goals (squared)": ("model.loss.goal_loss=squared",),
    "paper losses": ("loss=paper",),
    "+ winner-takes-all loss": ("loss=wta",),
    "+ no BEV reduction": ("model.bev_reduction=none",),
    "+ learned goal center": ("model.decoder.goal_center=learned",),
    "- top mode of least expected error (argmax probability)": ("model.top_mode=probability",),
    "- goal offsets relative to the speed (metres)": ("model.decoder.goal_offset=metres",),
    "+ SGCP attends to the agents too": ("model.decoder.sgcp_context=true",),
    "+ relaxed winner-takes-all goals (0.05)": ("model.loss.goal_relax=0.05",),
}
"""Row label -> overrides on top of the demo config with the label-raster BEV."""

EVAL_ONLY: tuple[str, ...] = ("model.top_mode",)
"""Keys that training never reads (only the scoring does)."""


def training_key(overrides: tuple[str, ...]) -> tuple[str, ...]:
    """The overrides that change training: rows with the same key share one training run."""
    return tuple(o for o in overrides if o.split("=", 1)[0] not in EVAL_ONLY)


def eval_top_mode(overrides: tuple[str, ...]) -> str | None:
    """The row's own ``model.top_mode`` (None: the config's)."""
    values = [o.split("=", 1)[1] for o in overrides if o.split("=", 1)[0] == "model.top_mode"]
    return values[-1] if values else None


def main() -> int:
    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=formatter)
    parser.add_argument("--out", type=Path, default=Path("bench_out/recipe_ablation"))
    parser.add_argument("--rows", default=None, help="comma-separated row numbers (default: all)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (1 for two lanes on 2 cores)")
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="extra overrides (every row)")
    args = parser.parse_args()
    numbered = list(enumerate(ROWS.items()))
    if args.rows:
        try:
            chosen = [int(i) for i in args.rows.split(",")]
        except ValueError:
            parser.error(f"--rows must be comma-separated row numbers, got {args.rows!r}")
        if bad := [i for i in chosen if not 0 <= i < len(numbered)]:
            parser.error(f"--rows {bad} out of range: the rows are 0..{len(numbered) - 1}")
        numbered = [numbered[i] for i in chosen]
    rows = [row for _, row in numbered]
    if args.threads < 1:
        parser.error(f"--threads must be at least 1, got {args.threads}")
    torch.set_num_threads(args.threads)
    base = [
        f"data.root={args.out / 'world'}",
        f"train.out_dir={args.out / 'runs'}",
        "train.overwrite=true",
        "sensor.mode=labels",
        "train.progress_bar=false",
        *args.overrides,
    ]
    configs = {  # run folders named by the row's number in ROWS, whichever rows run
        label: load_config("demo", [*base, f"train.name=row{i:02d}", *extra])
        for i, (label, extra) in numbered
    }
    first = next(iter(configs.values()))
    source = make_source(first.data.source, root=first.data.root, **dict(first.data.options))
    scores: dict[str, dict[str, float]] = {}
    curves = {}
    timings = {}
    trained: dict[tuple[str, ...], tuple[str, Path]] = {}  # training key -> (row label, checkpoint)
    overrides = dict(rows)
    for label, cfg in configs.items():
        key = training_key(overrides[label])
        if key in trained:
            source_label, ckpt = trained[key]
            print(f"{label}: scores the checkpoint of {source_label!r} (no training of its own)", flush=True)
        else:
            start = time.monotonic()
            result = fit(cfg)
            timings[label] = round(time.monotonic() - start, 1)
            found = result.last_checkpoint or result.best_checkpoint
            assert found is not None
            ckpt = found
            trained[key] = (label, ckpt)
            curves[label] = read_curve(Path(result.run_dir) / "csv" / "metrics.csv")
        res = evaluate(
            CheckpointPredictor(ckpt, top_mode=eval_top_mode(overrides[label])),
            source,
            cfg.data.val_split,
            protocols=("paper",),
            progress=False,
            max_agents=cfg.data.max_agents,
        )
        scores[label] = {**res["protocols"]["paper"], "num_scored": res["num_scored"]}
        shown = {c: round(scores[label][c], 3) for c in PAPER_COLUMNS}
        print(label, shown, f"{timings.get(label, 0.0)} s", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    steps = first.train.max_steps
    text = "\n".join(
        [
            f"## Recipe ablation: tiny BEVTraj on the label-raster BEV, {steps} steps x "
            f"{first.data.batch_size}, seed {first.train.seed}",
            "",
            results_table(scores),
            "",
            "training seconds: " + ", ".join(f"{k} {v:.0f}" for k, v in timings.items()),
        ]
    )
    (args.out / "results.md").write_text(text + "\n")
    (args.out / "results.json").write_text(json.dumps({"scores": scores, "timings_s": timings}, indent=2))
    write_curves_csv(curves, args.out / "learning_curves.csv")
    plot_curves(curves, args.out / "learning_curves.png")
    print("\n" + text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
