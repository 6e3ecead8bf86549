"""``bevtraj viz window|scene|channels``: pictures that explain a checkpoint (docs/visualisation.md).

* ``window``: one window in four panels (the BEV as RGB, modes with probabilities and SGCP goals,
  where BDA / SGCP / ITP / ITR sample the BEV): :func:`bevtraj.viz.window.plot_window`;
* ``scene``: every agent of one scene step, assembled into joint worlds:
  :func:`bevtraj.viz.worlds.plot_worlds`;
* ``channels``: a page of the BEV's channels for one window: :func:`bevtraj.viz.channels.plot_channels`.

The data default to the checkpoint's validation split (as ``bevtraj predict``).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from bevtraj.checks import device, int_at_least


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "viz",
        help="pictures that explain a checkpoint: a window, a scene's joint worlds, the BEV channels",
        description="Draw what a trained model does (--source, --root, --split: default the checkpoint's).",
    )
    kinds = parser.add_subparsers(dest="viz_command", metavar="KIND")
    window = kinds.add_parser("window", help="one window: BEV as RGB, modes, goals, deformable sampling")
    scene = kinds.add_parser("scene", help="one scene step: every agent, the joint worlds after matching")
    channels = kinds.add_parser("channels", help="one window: a page of BEV channels")
    for p in (window, scene, channels):
        p.add_argument(
            "--checkpoint", type=Path, required=True, metavar="CKPT", help="a .ckpt from `bevtraj train`"
        )
        p.add_argument("--out", type=Path, required=True, help="output PNG")
        p.add_argument("--source", default=None, help="dataset adapter (default: the checkpoint's)")
        p.add_argument("--root", default=None, help="dataset folder (default: the checkpoint's)")
        p.add_argument("--split", default=None, help="split (default: the checkpoint's validation split)")
        p.add_argument("--device", type=device, default="cpu", help="torch device")
    for p in (window, channels):
        p.add_argument(
            "--index", type=int_at_least(0), default=0, metavar="I", help="window of the split (default 0)"
        )
    channels.add_argument(
        "--channels", default=None, metavar="C,C,...", help="channel indices (default: the first 16)"
    )
    scene.add_argument("--scene", default=None, help="scene name (default: the split's first)")
    scene.add_argument(
        "--time", type=int, default=None, metavar="T", help="scene step of 'now' (default: see docs)"
    )
    scene.add_argument(
        "--worlds", type=int_at_least(1), default=6, metavar="S", help="joint worlds (default 6, at most K)"
    )
    window.set_defaults(func=run_window)
    scene.set_defaults(func=run_scene)
    channels.set_defaults(func=run_channels)
    parser.set_defaults(func=lambda args: parser.print_help() or 2)
    return parser


def _predictor(args: argparse.Namespace) -> Any:
    from bevtraj.checks import check_output_file
    from bevtraj.train.predictor import CheckpointPredictor

    check_output_file(args.out, "--out", (".png",))
    return CheckpointPredictor(args.checkpoint, args.device)


def _window_batch(args: argparse.Namespace, predictor: Any) -> Any:
    from bevtraj.data.collate import collate_samples
    from bevtraj.data.schema import DataError
    from bevtraj.train.predictor import dataset_for

    dataset, source, split = dataset_for(predictor, args.source, args.root, args.split)
    if not 0 <= args.index < len(dataset):  # type: ignore[arg-type]
        raise DataError(f"--index {args.index} is outside {source}/{split}'s {len(dataset)} windows")  # type: ignore[arg-type]
    return collate_samples([dataset[args.index]])


def run_window(args: argparse.Namespace) -> int:
    from bevtraj.viz.window import plot_window

    predictor = _predictor(args)
    batch = _window_batch(args, predictor)
    pred = predictor.predict(batch)
    picture = plot_window(
        batch, 0, pred, args.out, bev=predictor.bev(batch), range_m=predictor.config.model.bev_range_m
    )
    print(f"wrote {picture.path} ({batch.sample_ids[0]})")
    return 0


def run_channels(args: argparse.Namespace) -> int:
    from bevtraj.data.schema import DataError
    from bevtraj.viz.channels import plot_channels

    predictor = _predictor(args)
    batch = _window_batch(args, predictor)
    bev = predictor.bev(batch)
    if bev is None:
        raise DataError(f"checkpoint {args.checkpoint} reads no BEV (trajectory-only): no channels to draw")
    chosen = None if args.channels is None else _parse_channels(args.channels)
    try:
        picture = plot_channels(
            bev[0].numpy(),
            args.out,
            channels=chosen,
            range_m=predictor.config.model.bev_range_m,
            title=f"BEV channels of {batch.sample_ids[0]} ({bev.shape[1]} in all, each scaled on its own)",
        )
    except ValueError as err:
        raise DataError(f"--channels: {err}") from None
    print(f"wrote {picture.path} (channels {picture.channels[0]}..{picture.channels[-1]})")
    return 0


def _parse_channels(text: str) -> list[int]:
    from bevtraj.data.schema import DataError

    try:
        return [int(c) for c in text.split(",") if c.strip()]
    except ValueError:
        raise DataError(f"--channels must be comma-separated integers, got {text!r}") from None


def run_scene(args: argparse.Namespace) -> int:
    from bevtraj.data.schema import DataError
    from bevtraj.eval.multiworld import WorldAssemblyConfig
    from bevtraj.train.predictor import source_for
    from bevtraj.viz.explain import default_time
    from bevtraj.viz.worlds import plot_worlds

    predictor = _predictor(args)
    source, split = source_for(predictor, args.source, args.root, args.split)
    names = source.scene_names(split)
    if not names:
        raise DataError(f"{source.name}/{split} has no scenes")
    name = args.scene or names[0]
    if name not in names:
        raise DataError(f"{source.name}/{split} has no scene {name!r} (e.g. {', '.join(names[:3])})")
    scene = source.load_scene(name)
    t = default_time(scene, predictor) if args.time is None else args.time
    batch = predictor.scene_batch(scene, t)
    pred = predictor.predict(batch)
    k = pred.num_modes
    if not 1 <= args.worlds <= k:
        raise DataError(f"--worlds {args.worlds}: the model has K = {k} modes (1 <= S <= K)")
    picture = plot_worlds(
        batch,
        pred,
        args.out,
        config=WorldAssemblyConfig(num_worlds=args.worlds),
        range_m=predictor.config.model.bev_range_m,
    )
    print(f"wrote {picture.path} ({name} at step {t}: {batch.batch_size} agents, {args.worlds} worlds)")
    return 0
