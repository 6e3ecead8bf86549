"""``bevtraj evaluate``: score a predictor on a source's split (paper, nuScenes, Argoverse 2 metrics,
and the scene-level protocols: joint worlds and occupancy).

Predictors are built by name from :data:`PREDICTORS` (a factory per ``--model`` value that gets the
parsed arguments); a trained-model predictor registers itself there with
:func:`register_predictor` and may read its own options (e.g. a checkpoint path) from them.

``--protocol`` (repeatable): ``paper``, ``nuscenes``, ``av2`` (per target window; ``all`` = these
three, the default), ``scene`` (every agent of each frame, S = 6 joint worlds before / after the
paper's matching) and ``occupancy`` (future occupancy IoU with ground-truth and perceived histories);
see :mod:`bevtraj.eval.scene_eval`. A protocol the source cannot serve is refused before any work.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bevtraj.baselines import CTRV, ConstantVelocity, LaneFollowing
from bevtraj.checks import add_top_mode_argument, check_output_file, device, int_at_least
from bevtraj.data.sources.base import make_source, parse_source_options, source_names
from bevtraj.errors import InputError
from bevtraj.prediction import Predictor

if TYPE_CHECKING:
    from bevtraj.train.config import ExperimentConfig

PredictorFactory = Callable[[argparse.Namespace], Predictor]


def _checkpoint_predictor(args: argparse.Namespace) -> Predictor:
    from bevtraj.train.predictor import CheckpointPredictor

    if args.checkpoint is None:
        raise InputError("--model checkpoint needs --checkpoint CKPT")
    return CheckpointPredictor(args.checkpoint, args.device, args.top_mode)


TRAINED_BASELINES: tuple[str, ...] = ("mlp", "hdmap")
"""``--model`` names that are trained baselines: a checkpoint of ``bevtraj train NAME``."""


def _trained_baseline(name: str) -> PredictorFactory:
    """The factory of ``--model NAME``: a checkpoint of ``bevtraj train NAME`` (others refused)."""

    def factory(args: argparse.Namespace) -> Predictor:
        from bevtraj.train.predictor import CheckpointPredictor

        if args.checkpoint is None:
            raise InputError(f"--model {name} needs --checkpoint CKPT (a run of 'bevtraj train {name}')")
        predictor = CheckpointPredictor(args.checkpoint, args.device, args.top_mode)
        check_architecture(predictor, name, args.checkpoint)
        return predictor

    return factory


def check_architecture(predictor: Predictor, expected: str, path: Path) -> None:
    """Refuse a checkpoint of another architecture than ``--model`` names."""
    found = getattr(getattr(predictor, "config", None), "architecture", None)
    if found != expected:
        raise InputError(f"--model {expected}: {path} holds a {found!r} model, not {expected!r}")


PREDICTORS: dict[str, PredictorFactory] = {
    "cv": lambda args: ConstantVelocity(),
    "ctrv": lambda args: CTRV(),
    "lane_following": lambda args: LaneFollowing(),
    "checkpoint": _checkpoint_predictor,
    "mlp": _trained_baseline("mlp"),
    "hdmap": _trained_baseline("hdmap"),
}
"""``--model`` name -> factory(parsed args) -> predictor."""

PROTOCOL_CHOICES = ("paper", "nuscenes", "av2", "all", "scene", "occupancy")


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
        help="a `bevtraj train` checkpoint (--model checkpoint, mlp or hdmap; source/root/split default "
        "to its val data)",
    )
    parser.add_argument(
        "--source-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option of the source adapter, e.g. min_moving_distance=6 (repeatable)",
    )
    parser.add_argument(
        "--protocol",
        action="append",
        choices=PROTOCOL_CHOICES,
        default=None,
        help="metric protocol, repeatable (default all = paper, nuscenes, av2; also scene, occupancy)",
    )
    parser.add_argument(
        "--ego", action="store_true", help="also predict the ego at every frame (rows 'ego' and 'others')"
    )
    parser.add_argument(
        "--tracks",
        type=Path,
        default=None,
        metavar="FILE",
        help="a tracker's output (CSV, docs: bevtraj.data.tracker_output) for the perceived occupancy row",
    )
    parser.add_argument(
        "--tracking-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a parameter of the sim's tracking-error model, e.g. miss_prob=0.2 (repeatable)",
    )
    parser.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the results here")
    parser.add_argument(
        "--batch-size", type=int_at_least(1), default=64, metavar="N", help="windows per batch"
    )
    parser.add_argument(
        "--num-workers", type=int_at_least(0), default=0, metavar="N", help="data loader workers"
    )
    add_top_mode_argument(parser)
    parser.add_argument("--device", type=device, default="cpu", help="torch device (cpu, cuda, cuda:1 ...)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from bevtraj.eval.evaluate import PROTOCOLS, evaluate
    from bevtraj.eval.scene_eval import (
        SCENE_PROTOCOLS,
        SceneEvalConfig,
        check_scene_protocols,
        evaluate_scenes,
    )

    if args.json is not None:
        check_output_file(args.json, "--json")
    if args.top_mode is not None and args.checkpoint is None:
        raise InputError("--top-mode re-ranks a checkpoint's modes: give --checkpoint CKPT")
    source_options: dict[str, Any] = {}
    predictor: Predictor | None = None
    if args.checkpoint is not None:
        from bevtraj.train.predictor import CheckpointPredictor

        config = None
        if args.model in (None, "checkpoint", *TRAINED_BASELINES):  # read it once: model and data
            trained = CheckpointPredictor(args.checkpoint, args.device, args.top_mode)
            if args.model in TRAINED_BASELINES:
                check_architecture(trained, args.model, args.checkpoint)
            predictor, config = trained, trained.config
        source_options = checkpoint_data_defaults(args, config)
    source_options.update(parse_source_options(args.source_option))
    missing = [f"--{name}" for name in ("source", "split", "model") if getattr(args, name) is None]
    if missing:
        raise InputError(f"missing {', '.join(missing)} (or give --checkpoint CKPT)")
    if args.model not in PREDICTORS:
        raise InputError(f"unknown --model {args.model!r}; known models: {', '.join(sorted(PREDICTORS))}")
    chosen = args.protocol or ["all"]
    window = [p for p in PROTOCOLS if p in chosen or "all" in chosen]
    scene = [p for p in SCENE_PROTOCOLS if p in chosen]
    tracking = tracking_model(args.tracking_option)
    source = make_source(args.source, args.root, **source_options)
    source.check_split(args.split)
    check_scene_protocols(source, scene, SceneEvalConfig())
    if predictor is None:
        predictor = PREDICTORS[args.model](args)
    results: dict[str, Any] = {"protocols": {}, "slices": {}}
    if window:
        results = evaluate(
            predictor,
            source,
            args.split,
            protocols=window,
            batch_size=args.batch_size,
            progress=not args.no_progress,
            num_workers=args.num_workers,
            device=args.device,
            ego_targets=args.ego,
        )
    if scene:
        merge_results(
            results,
            evaluate_scenes(
                predictor,
                source,
                args.split,
                scene,
                tracks=args.tracks,
                tracking=tracking,
                batch_size=args.batch_size,
                device=args.device,
                progress=not args.no_progress,
            ),
        )
    stats = getattr(predictor, "stats", None)
    if stats:
        results["predictor_stats"] = dict(sorted(stats.items()))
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


def checkpoint_data_defaults(
    args: argparse.Namespace, config: ExperimentConfig | None = None
) -> dict[str, Any]:
    """Fill ``bevtraj evaluate --checkpoint`` arguments from the checkpoint's data config.

    Sets ``args.model = "checkpoint"`` when unset, and ``args.source`` / ``args.root`` /
    ``args.split`` (the validation split) when they were not given.

    Args:
        args: The parsed ``evaluate`` arguments.
        config: The checkpoint's configuration when it was read already (else it is read here).

    Returns:
        The source options to build it with (the checkpoint's, when its source is used).

    Raises:
        CheckpointError: When the checkpoint cannot be read.
    """
    if config is None:
        from bevtraj.train.checkpoint import checkpoint_config, read_checkpoint
        from bevtraj.train.config import from_dict

        checkpoint = read_checkpoint(args.checkpoint)
        config = from_dict(checkpoint_config(checkpoint, args.checkpoint), str(args.checkpoint))
    data = config.data
    if args.model is None:
        args.model = "checkpoint"
    same = args.source is None or args.source == data.source
    if args.source is None:
        args.source = data.source
    if same and args.root is None and data.root is not None:
        args.root = Path(data.root)
    if args.split is None:
        args.split = data.val_split if same else None
    return dict(data.options) if same else {}


def tracking_model(items: list[str]) -> Any:
    """``--tracking-option KEY=VALUE`` items -> a TrackingErrorModel (None without items)."""
    from bevtraj.sim.tracking import TrackingErrorModel

    if not items:
        return None
    options = parse_source_options(items)
    try:
        return TrackingErrorModel(**options)
    except (TypeError, ValueError) as err:
        raise InputError(f"bad --tracking-option: {err}") from None


def merge_results(results: dict[str, Any], scene: dict[str, Any]) -> dict[str, Any]:
    """Put the scene-level results (:func:`bevtraj.eval.scene_eval.evaluate_scenes`) beside the rest."""
    results["num_frames"] = scene["num_frames"]
    results.setdefault("protocols", {}).update(scene["protocols"])
    slices = results.setdefault("slices", {})
    for tag, part in scene["slices"].items():
        entry = slices.setdefault(tag, {"protocols": {}})
        entry["num_frames"] = part["num_frames"]
        entry["protocols"].update(part["protocols"])
    return results


def format_results(results: dict[str, Any]) -> str:
    """A readable table: one header + value row per protocol (and per world assembly / history
    source of the scene-level protocols), then the slices."""
    head = f"model {results.get('model', '?')} | {results.get('source', '?')} {results.get('split', '?')} | "
    counts = []
    if "num_scored" in results:
        counts.append(f"{results['num_scored']} scored of {results['num_windows']} windows")
    if "num_frames" in results:
        counts.append(f"{results['num_frames']} scene frames")
    skipped = results.get("num_skipped_scenes", 0)
    if skipped:
        counts.append(f"{skipped} unreadable scene(s) skipped (see the warning)")
    lines = [head + ", ".join(counts)]
    if results.get("predictor_stats"):
        lines.append(
            "predictor: " + ", ".join(f"{n} {what}" for what, n in results["predictor_stats"].items())
        )
    lines += _table(results["protocols"])
    for name, part in results.get("slices", {}).items():
        sizes = [f"{part[k]} {k[4:].replace('_', ' ')}" for k in ("num_scored", "num_frames") if k in part]
        lines += ["", f"slice {name}: {', '.join(sizes)}"]
        lines += _table(part["protocols"])
    return "\n".join(lines)


def _table(protocols: dict[str, dict[str, Any]]) -> list[str]:
    lines = []
    for protocol, metrics in protocols.items():
        notes = [f"{k} {v}" for k, v in metrics.items() if not isinstance(v, dict | float)]
        rows = {f"{protocol}/{k}": v for k, v in metrics.items() if isinstance(v, dict)}
        flat = {k: v for k, v in metrics.items() if isinstance(v, float)}
        if flat:
            rows = {protocol: flat, **rows}
        if notes:
            lines += ["", f"{protocol}: " + ", ".join(notes)]
        for label, values in rows.items():
            widths = [max(9, len(k) + 2) for k in values]
            name_w = max(10, len(label) + 2)
            head = f"{'protocol':<{name_w}}" + "".join(
                f"{k:>{w}}" for k, w in zip(values, widths, strict=True)
            )
            row = f"{label:<{name_w}}" + "".join(
                f"{v:>{w}.4f}" for v, w in zip(values.values(), widths, strict=True)
            )
            lines += ["", head, row]
    return lines
