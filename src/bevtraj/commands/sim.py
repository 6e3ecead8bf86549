"""``bevtraj sim``: generate the embedded world's scene cache, or preview one scene as a PNG."""

from __future__ import annotations

import argparse
from pathlib import Path

from bevtraj.checks import check_output_dir, check_output_file, int_at_least
from bevtraj.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from bevtraj.sim.config import LAYOUTS, PRESETS

    parser = sub.add_parser("sim", help="embedded multi-sensor driving world: generate scenes, preview one")
    actions = parser.add_subparsers(dest="sim_command", metavar="ACTION")
    gen = actions.add_parser("generate", help="generate scenes into the on-disk cache")
    gen.add_argument("--root", type=Path, required=True, help="cache folder")
    gen.add_argument("--train", type=int_at_least(0), default=200, help="train scenes")
    gen.add_argument("--val", type=int_at_least(0), default=40, help="val scenes")
    gen.add_argument("--test", type=int_at_least(0), default=40, help="test scenes")
    gen.add_argument("--preset", default="default", choices=PRESETS, help="world config preset")
    gen.add_argument("--workers", type=int_at_least(1), default=2, help="worker processes")
    gen.set_defaults(func=run_generate)
    prev = actions.add_parser("preview", help="draw one scene: BEV (LiDAR, labels, tracks) and 6 cameras")
    prev.add_argument("--seed", type=int_at_least(0), default=0, help="scene seed")
    prev.add_argument("--out", type=Path, required=True, help="output PNG")
    prev.add_argument("--preset", default="default", choices=PRESETS, help="world config preset")
    prev.add_argument(
        "--step", type=int_at_least(0), default=None, help="sensor step (default: the second sensor step)"
    )
    prev.add_argument("--layout", default=None, choices=LAYOUTS, help="force one road layout")
    prev.set_defaults(func=run_preview)
    parser.set_defaults(func=lambda args: parser.print_help() or 2)
    return parser


def run_generate(args: argparse.Namespace) -> int:
    from bevtraj.data.sources.sim.source import SimSource
    from bevtraj.sim.config import WorldConfig

    check_output_dir(args.root, "--root")
    source = SimSource(
        root=args.root,
        num_scenes={"train": args.train, "val": args.val, "test": args.test},
        config=WorldConfig.preset(args.preset),
        workers=args.workers,
    )
    for split in source.splits:
        source.ensure(split)
        print(f"{split}: {len(source.scene_names(split))} scenes in {source.cache.folder}")
    return 0


def run_preview(args: argparse.Namespace) -> int:
    from bevtraj.sim.config import WorldConfig
    from bevtraj.sim.world import build_world
    from bevtraj.viz.sim_preview import draw_preview

    check_output_file(args.out, "--out", (".png",))
    cfg = WorldConfig.preset(args.preset)
    if args.layout:
        cfg = cfg.with_updates(layouts=(args.layout,))
    steps = cfg.sensor_steps()
    t = steps[min(1, len(steps) - 1)] if args.step is None else args.step
    if not t < cfg.num_steps - 1:
        raise InputError(f"--step {t}: outside 0..{cfg.num_steps - 2} (preset {args.preset!r} scenes)")
    world = build_world(args.seed, cfg)
    draw_preview(world, t, args.out)
    print(f"wrote {args.out} (seed {args.seed}, step {t}, {world.network.layout}, tags {sorted(world.tags)})")
    return 0
