"""``bevtraj evaluate``: score a predictor on a source's split (paper, nuScenes, Argoverse 2 metrics).

Predictors are built by name from :data:`PREDICTORS` (a factory per ``--model`` value that gets the
parsed arguments); a trained-model predictor registers itself there with
:func:`register_predictor` and may read its own options (e.g. a checkpoint path) from them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bevtraj.baselines import CTRV, ConstantVelocity
from bevtraj.checks import check_output_file, device, int_at_least
from bevtraj.data.sources.base import make_source, parse_source_options, source_names
from bevtraj.errors import InputError
from bevtraj.prediction import Predictor

PredictorFactory = Callable[[argparse.Namespace], Predictor]


def _checkpoint_predictor(args: argparse.Namespace) -> Predictor:
    from bevtraj.train.predictor import CheckpointPredictor

    if args.checkpoint is None:
        raise InputError("--model checkpoint needs --checkpoint CKPT")
    return CheckpointPredictor(args.checkpoint, args.device)


PREDICTORS: dict[str, PredictorFactory] = {
    "cv": lambda args: ConstantVelocity(),
    "ctrv": lambda args: CTRV(),
    "checkpoint": _checkpoint_predictor,
}
"""``--model`` name -> factory(parsed args) -> predictor."""

PROTOCOL_CHOICES = ("paper", "nuscenes", "av2", "all")


def register_predictor(name: str, factory: PredictorFactory) -> None:
    """Make ``--model name`` build a predictor with ``factory(args)``."""
    PREDICTORS[name] = factory


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "evaluate",
        help="score a predictor on a dataset split (paper / nuScenes / Argoverse 2 metrics)",
        description="Run a predictor over every window of a split and print the metrics table.",
    )
    parser.add_argument("--source", default=None, choices=source_names(), help="dataset adapter")
    parser.add_argument("--root", type=Path, default=None, help="dataset folder (for real-data sources)")
    parser.add_argument("--split", default=None, help="split name, e.g. mini_val")
    parser.add_argument("--model", default=None, help=f"predictor: {', '.join(sorted(PREDICTORS))}")
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        metavar="CKPT",
        help="a `bevtraj train` checkpoint (--model checkpoint; source/root/split default to its val data)",
    )
    parser.add_argument(
        "--source-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option of the source adapter, e.g. min_moving_distance=6 (repeatable)",
    )
    parser.add_argument("--protocol", default="all", choices=PROTOCOL_CHOICES, help="metric protocol")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the results here")
    parser.add_argument(
        "--batch-size", type=int_at_least(1), default=64, metavar="N", help="windows per batch"
    )
    parser.add_argument(
        "--num-workers", type=int_at_least(0), default=0, metavar="N", help="data loader workers"
    )
    parser.add_argument("--device", type=device, default="cpu", help="torch device (cpu, cuda, cuda:1 ...)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from bevtraj.eval.evaluate import PROTOCOLS, evaluate

    if args.json is not None:
        check_output_file(args.json, "--json")
    source_options: dict[str, Any] = {}
    predictor: Predictor | None = None
    if args.checkpoint is not None:
        from bevtraj.train.predictor import CheckpointPredictor, checkpoint_data_defaults

        config = None
        if args.model in (None, "checkpoint"):  # read the checkpoint once, for the model and its data
            trained = CheckpointPredictor(args.checkpoint, args.device)
            predictor, config = trained, trained.config
        source_options = checkpoint_data_defaults(args, config)
    source_options.update(parse_source_options(args.source_option))
    missing = [f"--{name}" for name in ("source", "split", "model") if getattr(args, name) is None]
    if missing:
        raise InputError(f"missing {', '.join(missing)} (or give --checkpoint CKPT)")
    if args.model not in PREDICTORS:
        raise InputError(f"unknown --model {args.model!r}; known models: {', '.join(sorted(PREDICTORS))}")
    protocols = PROTOCOLS if args.protocol == "all" else (args.protocol,)
    source = make_source(args.source, args.root, **source_options)
    source.check_split(args.split)
    if predictor is None:
        predictor = PREDICTORS[args.model](args)
    results = evaluate(
        predictor,
        source,
        args.split,
        protocols=protocols,
        batch_size=args.batch_size,
        progress=not args.no_progress,
        num_workers=args.num_workers,
        device=args.device,
    )
    results = {
        "source": args.source,
        "root": None if args.root is None else str(args.root),
        "split": args.split,
        "model": args.model,
        **results,
    }
    print(format_results(results))
    if args.json is not None:
        from bevtraj.train.checkpoint import atomic_write_text

        atomic_write_text(args.json, json.dumps(results, indent=2) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


def format_results(results: dict[str, Any]) -> str:
    """A readable table: one header + value row per protocol, then the slices."""
    skipped = results.get("num_skipped_scenes", 0)
    lines = [
        f"model {results.get('model', '?')} | {results.get('source', '?')} {results.get('split', '?')} | "
        f"{results['num_scored']} scored of {results['num_windows']} windows"
        + (f" | {skipped} unreadable scene(s) skipped (see the warning)" if skipped else "")
    ]
    lines += _table(results["protocols"])
    for name, part in results.get("slices", {}).items():
        lines += ["", f"slice {name}: {part['num_scored']} scored"]
        lines += _table(part["protocols"])
    return "\n".join(lines)


def _table(protocols: dict[str, dict[str, float]]) -> list[str]:
    lines = []
    for protocol, metrics in protocols.items():
        widths = [max(9, len(k) + 2) for k in metrics]
        head = f"{'protocol':<10}" + "".join(f"{k:>{w}}" for k, w in zip(metrics, widths, strict=True))
        row = f"{protocol:<10}" + "".join(
            f"{v:>{w}.4f}" for v, w in zip(metrics.values(), widths, strict=True)
        )
        lines += ["", head, row]
    return lines
