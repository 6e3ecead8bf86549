"""``bevtraj predict --checkpoint CKPT --out preds.npz``: write a model's predictions to a file.

The file format is documented in docs/predictions.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bevtraj.checks import add_top_mode_argument, check_output_file, device, int_at_least


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "predict",
        help="run a trained checkpoint over a split and write the predictions (.npz)",
        description=(
            "Predict every window of a split with a checkpoint and write sample ids, world- and "
            "target-frame trajectories, probabilities and goals to an .npz (docs/predictions.md). "
            "--source / --root / --split default to the checkpoint's validation data."
        ),
    )
    parser.add_argument("--checkpoint", type=Path, required=True, help="a .ckpt from `bevtraj train`")
    parser.add_argument("--out", type=Path, required=True, help="output .npz file")
    parser.add_argument("--source", default=None, help="dataset adapter (default: the checkpoint's)")
    parser.add_argument("--root", default=None, help="dataset folder (default: the checkpoint's)")
    parser.add_argument("--split", default=None, help="split (default: the checkpoint's validation split)")
    parser.add_argument(
        "--batch-size", type=int_at_least(1), default=32, metavar="N", help="windows per batch"
    )
    parser.add_argument(
        "--max-samples", type=int_at_least(1), default=None, metavar="N", help="only the first N windows"
    )
    add_top_mode_argument(parser)
    parser.add_argument("--device", type=device, default="cpu", help="torch device (cpu, cuda, cuda:1 ...)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from bevtraj.train.predictor import CheckpointPredictor, dataset_for, write_predictions

    check_output_file(args.out, "--out", (".npz",))
    predictor = CheckpointPredictor(args.checkpoint, args.device, args.top_mode)
    dataset, source, split = dataset_for(predictor, args.source, args.root, args.split, args.max_samples)
    count = write_predictions(
        predictor,
        args.out,
        dataset,
        source=source,
        split=split,
        model=predictor.name,
        checkpoint=str(args.checkpoint),
        batch_size=args.batch_size,
        progress=not args.no_progress,
    )
    print(f"wrote {count} predictions to {args.out}")
    return 0
