"""``bevtraj train CONFIG [key=value ...]``: train BEVTraj with Lightning from a YAML config."""

from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "train",
        help="train a model from a config (packaged: tiny, paper, nuscenes, av2, demo, mlp, hdmap; or YAML)",
        description=(
            "Train BEVTraj. CONFIG is a packaged config name or a YAML path; key=value overrides follow "
            "(e.g. train.max_epochs=3 data.batch_size=4 train.devices=4). The resolved config is checked "
            "before anything starts and saved beside the checkpoints. Resume with train.resume=last; a run "
            "folder that already holds checkpoints is refused unless train.resume or train.overwrite=true "
            "is given."
        ),
    )
    parser.add_argument("config", help="packaged config name or YAML file")
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="config overrides")
    parser.add_argument("--print-config", action="store_true", help="print the resolved config and exit")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from bevtraj.progress import is_quiet
    from bevtraj.train.config import ConfigError, load_config, to_yaml

    overrides = [*args.overrides, "train.progress_bar=false"] if is_quiet() else args.overrides
    cfg = load_config(args.config, overrides)
    if args.print_config:
        print(to_yaml(cfg), end="")
        return 0
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    from bevtraj.train.trainer import fit

    try:
        result = fit(cfg)
    except MisconfigurationException as err:  # e.g. more devices than this machine has
        raise ConfigError(f"Lightning refused the training setup (train.*): {err}") from None
    print(f"run folder   {result.run_dir}")
    print(f"last         {result.last_checkpoint}")
    score = "n/a" if result.best_score is None else f"{result.best_score:.4f}"
    print(f"best         {result.best_checkpoint} (val/minFDE10 {score})")
    return 0
