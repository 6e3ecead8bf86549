"""``bevtraj pretrain``: pre-train the sensor encoder on BEV map segmentation and report IoU per class."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from bevtraj.checks import check_output_file, device, int_at_least, positive_float
from bevtraj.data.sources.base import source_names
from bevtraj.errors import InputError
from bevtraj.model.sensor_encoder.seg_head import SEG_LOSSES


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "pretrain",
        help="pre-train the sensor encoder on BEV map segmentation (IoU per class)",
        description="Pre-train the sensor encoder (cameras + LiDAR -> BEV) on BEV map segmentation "
        "against the source's BEV label rasters; prints the per-class IoU after every epoch and writes "
        "a checkpoint plus PNG plots beside it.",
    )
    parser.add_argument("--source", default="sim", choices=source_names(), help="data source (default: sim)")
    parser.add_argument("--root", default=None, help="source root / cache folder")
    parser.add_argument("--preset", default="tiny", choices=("tiny", "paper"), help="encoder sizes")
    parser.add_argument("--mode", default=None, choices=("fused", "lidar", "camera"), help="encoder mode")
    parser.add_argument("--epochs", type=int_at_least(1), default=1)
    parser.add_argument("--batch-size", type=int_at_least(1), default=2)
    parser.add_argument("--lr", type=positive_float, default=1e-3, help="peak learning rate (AdamW)")
    parser.add_argument(
        "--source-option",
        "--source-opt",
        dest="source_option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="source constructor option (repeatable), e.g. config=tiny num_scenes.train=8 workers=1",
    )
    parser.add_argument("--train-split", default="train")
    parser.add_argument("--val-split", default="val")
    parser.add_argument(
        "--max-frames", type=int_at_least(1), default=None, help="cap the sensor frames per split"
    )
    parser.add_argument("--num-workers", type=int_at_least(0), default=0)
    parser.add_argument(
        "--cache-size",
        type=int_at_least(1),
        default=8,
        help="scenes kept decoded in memory (default 8); one at least the split's scene count decodes "
        "each scene once per run instead of once per visit of a shuffled epoch",
    )
    parser.add_argument("--loss", default="focal", choices=SEG_LOSSES)
    parser.add_argument("--seed", type=int_at_least(0), default=0)
    parser.add_argument("--device", type=device, default="cpu", help="torch device (cpu, cuda, cuda:1 ...)")
    parser.add_argument(
        "--out", type=Path, required=True, help="checkpoint path (CKPT.ckpt); plots go beside it"
    )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing --out checkpoint (refused otherwise)"
    )
    parser.add_argument(
        "overrides",
        nargs="*",
        metavar="KEY=VALUE",
        help="encoder config overrides, e.g. camera.depth_step=2.0 augment.enabled=false",
    )
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from bevtraj.data.schema import DataError
    from bevtraj.data.sources.base import parse_source_options
    from bevtraj.model.sensor_encoder import SensorEncoderConfig, sensor_encoder_preset
    from bevtraj.model.sensor_encoder.seg_head import CLASS_NAMES
    from bevtraj.train.pretrain import PretrainConfig, frame_loader, predict_first_sample, pretrain
    from bevtraj.viz.pretrain import plot_history, plot_prediction

    out = check_pretrain_out(args.out, args.overwrite)
    base = OmegaConf.structured(sensor_encoder_preset(args.preset))
    if args.mode:
        base.mode = args.mode
    try:
        merged = OmegaConf.merge(base, OmegaConf.from_dotlist(list(args.overrides)))
        encoder_cfg = OmegaConf.to_object(merged)
        assert isinstance(encoder_cfg, SensorEncoderConfig)
        encoder_cfg.validate()
    except (OmegaConfBaseException, ValueError) as err:
        key = getattr(err, "full_key", None)
        where = f" {key}" if key else ""
        raise DataError(f"bad encoder config override{where}: {str(err).splitlines()[0]}") from err
    source_options = parse_source_options(args.source_option)
    cfg = PretrainConfig(encoder=encoder_cfg, epochs=args.epochs, lr=args.lr, loss=args.loss, seed=args.seed)
    torch.manual_seed(args.seed)
    train, val = (
        frame_loader(
            args.source,
            args.root,
            split,
            args.batch_size,
            shuffle,
            args.max_frames,
            args.num_workers,
            args.seed,
            source_options,
            encoder_cfg.mode,
            cache_size=args.cache_size,
        )
        for split, shuffle in ((args.train_split, True), (args.val_split, False))
    )
    print(
        f"pretrain: {len(train.dataset)} train / {len(val.dataset)} val frames "  # type: ignore[arg-type]
        f"({args.source}), encoder {args.preset} mode {encoder_cfg.mode}, device {args.device}"
    )

    def report(epoch: int, metrics: dict[str, float]) -> None:
        ious = "  ".join(f"{name} {_fmt(metrics[f'val_{name}'])}" for name in CLASS_NAMES)
        print(
            f"epoch {epoch}: train loss {metrics['train_loss']:.4f}  val loss {metrics['val_loss']:.4f}  "
            f"IoU {ious}  mean {_fmt(metrics['val_mean_iou'])}"
        )

    result = pretrain(cfg, train, val, out=out, device=args.device, on_epoch=report)
    curve_path, sample_path = plot_paths(out)
    curve = plot_history(result.history, curve_path)
    labels, probs = predict_first_sample(result.model, next(iter(val)).to(args.device))
    sample = plot_prediction(labels, probs, result.model.encoder.grid.range_m, sample_path)
    print(f"checkpoint {out}\nplots {curve} {sample}")
    return 0


def check_pretrain_out(out: Path, overwrite: bool) -> Path:
    """Refuse an unwritable ``--out``, and an existing one (an earlier pre-training) unless ``overwrite``."""
    check_output_file(out, "--out", (".ckpt", ".pt", ".pth"))
    for path in plot_paths(out):
        check_output_file(path, "--out")
    if out.exists() and not overwrite:
        raise InputError(
            f"--out {out}: the file exists (an earlier pre-training?); pass --overwrite to replace it"
        )
    return out


def plot_paths(out: Path) -> tuple[Path, Path]:
    """The IoU-curve and prediction PNGs written beside the checkpoint."""
    return out.with_suffix(".iou.png"), out.with_suffix(".pred.png")


def _fmt(value: float) -> str:
    return "n/a" if math.isnan(value) else f"{value:.3f}"
