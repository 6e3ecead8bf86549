"""Decoder runtime against the number of modes, deformable vs vanilla BEV attention (paper Table VII).

Times the Iterative Deformable Decoder (SGCP -> ITP -> L x ITR) of a preset with
``model.decoder.bev_attention`` = ``deformable`` (the paper's) and ``vanilla`` (global attention over
every BEV cell, :mod:`bevtraj.nn.global_attention`) at K = 10, 16, 64, 128, 256 modes, in one run.
Both variants get the same inputs (one seeded target history, scene context C and decoder BEV of the
preset's size, channels-last as the model passes it); each time is the median of ``--repeats``
forwards in eval mode without gradients, after ``--warmup`` untimed ones. Prints a table with the
vanilla / deformable ratio per K and the growth of the deformable time from the first K to the last
(the paper, on an RTX 4090: 1.42x at K = 10, 3.25x at K = 64, deformable growth 4.33x to K = 256).

    .venv/bin/python benchmarks/decoder_runtime.py [--preset paper] [--modes 10 16 64 128 256]
        [--batch 1] [--warmup 1] [--repeats 5] [--threads 2] [--device cpu] [--json FILE]

JSON: one entry per K, ``{"10": {"deformable_ms", "vanilla_ms", "ratio"}, ...}``, and ``"meta"``
(device, preset, batch, warm-up, repeats, threads, torch version, deformable / vanilla growth).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from bevtraj.conventions import MAX_AGENTS, NUM_AGENT_FEATURES, PAST_STEPS, AgentFeature
from bevtraj.model.config import ModelConfig, model_preset, resolve
from bevtraj.model.decoder.decoder import IterativeDeformableDecoder
from bevtraj.nn.global_attention import BEV_ATTENTIONS

DEFAULT_MODES: tuple[int, ...] = (10, 16, 64, 128, 256)


def decoder_inputs(
    cfg: ModelConfig, batch: int, device: torch.device, seed: int = 0
) -> dict[str, torch.Tensor]:
    """One seeded set of decoder inputs: a target driving straight at 8 m/s, C (B, N, D), BEV (B, D, H, W).

    Args:
        cfg: The resolved model config (D, BEV size).
        batch: B.
        device: Where the tensors live.
        seed: Seed of the random context and BEV.

    Returns:
        Keyword arguments of ``IterativeDeformableDecoder.forward``.
    """
    g = torch.Generator().manual_seed(seed)
    t = (torch.arange(PAST_STEPS) - (PAST_STEPS - 1)) * 0.1
    past = torch.zeros(batch, PAST_STEPS, NUM_AGENT_FEATURES)
    past[..., AgentFeature.X] = 8.0 * t
    past[..., AgentFeature.VX] = 8.0
    past[..., AgentFeature.COS_HEADING] = 1.0
    past[..., AgentFeature.LENGTH], past[..., AgentFeature.WIDTH] = 4.5, 1.9
    past[..., AgentFeature.TYPE_VEHICLE] = past[..., AgentFeature.IS_TARGET] = 1.0
    past[..., AgentFeature.TIME_OFFSET] = t
    bev = torch.randn(batch, cfg.d_model, cfg.bev_size, cfg.bev_size, generator=g)
    inputs = {
        "target_past": past,
        "target_valid": torch.ones(batch, PAST_STEPS, dtype=torch.bool),
        "target_to_ego": torch.tensor([[5.0, -3.0, 0.2]]).repeat(batch, 1),
        "context": torch.randn(batch, MAX_AGENTS, cfg.d_model, generator=g),
        "context_mask": torch.ones(batch, MAX_AGENTS, dtype=torch.bool),
        "bev": bev.contiguous(memory_format=torch.channels_last),
    }
    return {k: v.to(device) for k, v in inputs.items()}


def time_decoder(
    decoder: torch.nn.Module, inputs: dict[str, torch.Tensor], warmup: int, repeats: int, device: torch.device
) -> float:
    """Median forward time in milliseconds over ``repeats`` runs after ``warmup`` untimed ones."""

    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    times = []
    with torch.no_grad():
        for i in range(warmup + repeats):
            sync()
            start = time.perf_counter()
            decoder(**inputs)
            sync()
            if i >= warmup:
                times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def run(
    preset: str, modes: tuple[int, ...], batch: int, warmup: int, repeats: int, device: torch.device
) -> dict[str, Any]:
    """Time both attentions at every K (same inputs for both); see the module docstring for the keys."""
    base = model_preset(preset)
    inputs = decoder_inputs(base, batch, device)
    rows: dict[str, dict[str, float]] = {}
    for k in modes:
        row: dict[str, float] = {}
        for kind in BEV_ATTENTIONS:
            cfg = resolve(replace(base, num_modes=k, decoder=replace(base.decoder, bev_attention=kind)))
            torch.manual_seed(0)
            decoder = IterativeDeformableDecoder(cfg).to(device).eval()
            row[f"{kind}_ms"] = time_decoder(decoder, inputs, warmup, repeats, device)
            print(f"  K = {k:>3} {kind:<10} {row[f'{kind}_ms']:10.1f} ms", flush=True)
        row["ratio"] = row["vanilla_ms"] / row["deformable_ms"]
        rows[str(k)] = row
    first, last = rows[str(modes[0])], rows[str(modes[-1])]
    return {
        "modes": rows,
        "deformable_growth": last["deformable_ms"] / first["deformable_ms"],
        "vanilla_growth": last["vanilla_ms"] / first["vanilla_ms"],
    }


def device_name(device: torch.device) -> str:
    """The card's name on CUDA, else the CPU with its core count."""
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    import os

    return f"CPU {platform.processor() or platform.machine()} ({os.cpu_count()} cores)"


def main(argv: list[str] | None = None) -> int:
    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=formatter)
    parser.add_argument("--preset", default="paper", choices=("paper", "tiny"))
    parser.add_argument("--modes", nargs="+", type=int, default=list(DEFAULT_MODES))
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--json", type=Path, default=None, metavar="FILE")
    args = parser.parse_args(argv)
    if args.batch < 1 or args.repeats < 1 or args.warmup < 0 or min(args.modes) < 1:
        parser.error("--batch, --repeats and every --modes value must be >= 1, --warmup >= 0")
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    name = device_name(device)
    print(f"decoder runtime, preset {args.preset}, batch {args.batch}, {name}, threads {args.threads}")
    result = run(args.preset, tuple(args.modes), args.batch, args.warmup, args.repeats, device)
    print(f"\nmedian of {args.repeats} after {args.warmup} warm-up; {name}")
    print(f"{'K':>5} {'deformable ms':>14} {'vanilla ms':>11} {'vanilla/deform':>15}")
    for k, row in result["modes"].items():
        print(f"{k:>5} {row['deformable_ms']:>14.1f} {row['vanilla_ms']:>11.1f} {row['ratio']:>14.2f}x")
    print(
        f"deformable time K = {args.modes[0]} -> {args.modes[-1]}: {result['deformable_growth']:.2f}x "
        f"(vanilla {result['vanilla_growth']:.2f}x)"
    )
    if args.json is not None:
        meta = {
            "device": name,
            "preset": args.preset,
            "batch": args.batch,
            "warmup": args.warmup,
            "repeats": args.repeats,
            "threads": args.threads,
            "torch": torch.__version__,
            "deformable_growth": result["deformable_growth"],
            "vanilla_growth": result["vanilla_growth"],
        }
        payload = {**result["modes"], "meta": meta}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
