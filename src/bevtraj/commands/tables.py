"""``bevtraj tables``: the paper's tables I/II, III-VI, VIII-X, XI/XII and XIII on the embedded world.

Trains every model the tables need (constant velocity and CTRV need none; the MLP, the HD-map
baseline, the trajectory-only variant, BEVTraj and its ablations train with the demo recipe for the budget's
optimizer steps), scores them on the held-out split and writes Markdown tables with the paper's
columns, each stating the command, the budget and the seed (see :mod:`bevtraj.tables.runner`).
Budgets (``--budget``): smoke (the pipeline in about a minute), demo (806 s measured on two CPU
cores), accuracy (900 steps per model). Table VII is ``benchmarks/decoder_runtime.py``.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from bevtraj.tables.budgets import BUDGETS
    from bevtraj.tables.specs import TABLES

    parser = sub.add_parser(
        "tables",
        help="regenerate the paper's tables on the embedded world (train, evaluate, write Markdown)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument(
        "--budget", default="demo", choices=sorted(BUDGETS), help="training budget (default demo)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of every training run (default 0)")
    parser.add_argument(
        "--tables",
        default=None,
        metavar="LIST",
        help=f"comma-separated tables (default all: {','.join(TABLES)})",
    )
    parser.add_argument(
        "overrides", nargs="*", metavar="key=value", help="extra overrides of every trained model"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide progress bars")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from bevtraj.data.schema import DataError
    from bevtraj.tables.budgets import BUDGETS
    from bevtraj.tables.runner import generate_tables
    from bevtraj.tables.specs import TABLES
    from bevtraj.train.checkpoint import CheckpointError
    from bevtraj.train.config import ConfigError

    tables = None if args.tables is None else [t.strip() for t in args.tables.split(",") if t.strip()]
    unknown = [t for t in tables or [] if t not in TABLES]
    if unknown:
        raise DataError(f"unknown table(s) {', '.join(unknown)}; choose from {', '.join(TABLES)}")
    try:
        generate_tables(
            args.out,
            BUDGETS[args.budget],
            tables=tables,
            seed=args.seed,
            overrides=args.overrides,
            command=shlex.join(["bevtraj", *sys.argv[1:]]) if sys.argv[1:2] == ["tables"] else None,
            progress=not args.no_progress,
        )
    except (ConfigError, CheckpointError) as err:
        print(f"bevtraj tables: error: {err}", file=sys.stderr)
        return 2
    return 0
