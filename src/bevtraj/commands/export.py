"""``bevtraj export CKPT --out model.onnx``: a trained checkpoint as an ONNX graph (docs/export.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from bevtraj.checks import int_at_least


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = sub.add_parser(
        "export",
        help="export a checkpoint to ONNX (trajectory model with a BEV input, or the LiDAR-only path)",
        description=(
            "Write the checkpoint's model as an ONNX graph with static shapes (B windows, the "
            "checkpoint's N agent slots, P LiDAR points). --input: none (trajectory-only), bev (a "
            "precomputed BEV map), lidar (the LiDAR-only sensor encoder), auto (the checkpoint's own). "
            "The camera lift-splat has no ONNX export. Needs the export extra (onnx, onnxruntime)."
        ),
    )
    from bevtraj.export.spec import DEFAULT_MAX_POINTS, DEFAULT_OPSET

    parser.add_argument("checkpoint", type=Path, metavar="CKPT", help="a .ckpt from `bevtraj train`")
    parser.add_argument("--out", type=Path, required=True, help="output .onnx file")
    parser.add_argument(
        "--input", default="auto", choices=("auto", "none", "bev", "lidar"), help="input kind"
    )
    parser.add_argument(
        "--opset", type=int, default=DEFAULT_OPSET, help=f"ONNX opset (default {DEFAULT_OPSET})"
    )
    parser.add_argument(
        "--batch-size", type=int_at_least(1), default=1, metavar="B", help="windows per call (default 1)"
    )
    parser.add_argument(
        "--max-points",
        type=int_at_least(1),
        default=DEFAULT_MAX_POINTS,
        metavar="P",
        help=f"LiDAR points per window, kind lidar (default {DEFAULT_MAX_POINTS})",
    )
    parser.add_argument(
        "--verify",
        action="store_true",
        help="run onnxruntime on example inputs and print the error vs PyTorch",
    )
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from bevtraj.checks import check_output_file
    from bevtraj.export.onnx_export import export_onnx, verify_onnx

    check_output_file(args.out, "--out", (".onnx",))
    info = export_onnx(
        args.checkpoint,
        args.out,
        kind=args.input,
        opset=args.opset,
        batch_size=args.batch_size,
        max_points=args.max_points,
    )
    shapes = ", ".join(f"{name} {tuple(shape)}" for name, shape in info.inputs.items())
    print(f"wrote {info.path} (input {info.kind}, opset {info.opset}, {info.seconds:.1f} s): {shapes}")
    if args.verify:
        diffs = verify_onnx(info.path, args.checkpoint)
        print("max |onnxruntime - PyTorch|: " + ", ".join(f"{k} {v:.2e}" for k, v in diffs.items()))
    return 0
