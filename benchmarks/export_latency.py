"""PyTorch vs onnxruntime CPU latency of the exported graphs, side by side.

Usage: ``python benchmarks/export_latency.py [--checkpoint CKPT] [--kinds none bev lidar]
[--batch-size 1] [--runs 10] [--threads 2] [--max-points 30000]``

Without ``--checkpoint`` it writes untrained ``tiny`` checkpoints (trajectory-only for ``none``,
``sensor.mode=precomputed`` for ``bev``, ``sensor.mode=lidar`` for ``lidar``): latency does not
depend on the weights. Each kind is exported with ``bevtraj.export.onnx_export.export_onnx`` and fed
the export's own example inputs (every agent slot and every LiDAR point in use, so nothing is
padded away). PyTorch runs the same graph module (eval mode, no gradients); both sides get
``--threads`` threads. Latency = median over ``--runs`` calls after two warm-up calls; the ratio is
PyTorch / onnxruntime (> 1: onnxruntime is faster).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch

from bevtraj.export.graph import OUTPUTS, ExportGraph, input_names
from bevtraj.export.onnx_export import example_inputs, export_onnx
from bevtraj.train.checkpoint import write_model_checkpoint
from bevtraj.train.config import load_config
from bevtraj.train.predictor import CheckpointPredictor

OVERRIDES = {
    "none": ["model.use_bev=false"],
    "bev": ["sensor.mode=precomputed"],
    "lidar": ["sensor.mode=lidar"],
}


def median_ms(call: Callable[[], object], runs: int) -> float:
    """Median wall time of ``call()`` in milliseconds, after two warm-up calls."""
    call()
    call()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        call()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def time_kind(checkpoint: Path, kind: str, folder: Path, args: argparse.Namespace) -> dict[str, object]:
    """Export ``checkpoint`` as ``kind`` and time both runtimes on the export's example inputs."""
    import onnxruntime as ort

    info = export_onnx(
        checkpoint, folder / f"{kind}.onnx", kind=kind, batch_size=args.batch_size, max_points=args.max_points
    )
    predictor = CheckpointPredictor(checkpoint)
    names = input_names(kind)
    inputs = example_inputs(predictor, kind, args.batch_size, args.max_points)
    graph = ExportGraph(predictor.model, kind).eval()
    tensors = tuple(inputs[n] for n in names)

    def torch_call() -> object:
        with torch.no_grad():
            return graph(*tensors)

    options = ort.SessionOptions()
    options.intra_op_num_threads = args.threads
    options.log_severity_level = 3
    session = ort.InferenceSession(str(info.path), options, providers=["CPUExecutionProvider"])
    feeds = {n: inputs[n].numpy() for n in names}
    torch_ms = median_ms(torch_call, args.runs)
    ort_ms = median_ms(lambda: session.run(list(OUTPUTS), feeds), args.runs)
    agents = "x".join(map(str, inputs["agents_past"].shape[:2]))
    extra = [f"{n} {'x'.join(map(str, inputs[n].shape))}" for n in names if n in ("bev", "lidar")]
    shapes = ", ".join([f"B x N = {agents}", *extra])
    return {
        "kind": kind,
        "inputs": shapes,
        "torch": torch_ms,
        "ort": ort_ms,
        "mb": info.path.stat().st_size / 1e6,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=None, help="one checkpoint (default: tiny ones)")
    parser.add_argument("--kinds", nargs="+", default=["none", "bev", "lidar"], choices=list(OVERRIDES))
    parser.add_argument("--batch-size", type=int, default=1)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--max-points", type=int, default=30_000)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bevtraj-latency-") as tmp:
        folder = Path(tmp)
        for kind in args.kinds:
            ckpt = args.checkpoint or write_model_checkpoint(
                load_config("tiny", OVERRIDES[kind]), folder / f"{kind}.ckpt"
            )
            rows.append(time_kind(ckpt, kind, folder, args))
    print(
        f"\nCPU latency per call, batch {args.batch_size}, {args.threads} threads each, "
        f"median of {args.runs} calls (torch {torch.__version__})"
    )
    print(
        f"{'input':<6} {'inputs':<40} {'ONNX MB':>8} {'PyTorch ms':>11} {'onnxruntime ms':>15} {'ratio':>6}"
    )
    for r in rows:
        print(
            f"{r['kind']:<6} {r['inputs']:<40} {r['mb']:>8.2f} {r['torch']:>11.1f} {r['ort']:>15.1f} "
            f"{r['torch'] / r['ort']:>6.2f}"  # type: ignore[operator]
        )


if __name__ == "__main__":
    main()
