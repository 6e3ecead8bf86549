"""Training throughput (not a test): one BEVTraj training step with sensors, phase by phase.

Two setups on the same embedded-world windows, measured side by side in one run:

* ``before``: the tiny model with the paper's decoder structure (a token per future step, two
  Pre-Encoder layer pairs, 32 agent slots), the sensor encoder trained end to end at batch 8, and
  every window decoding its sensor frame from the shard again (the loader of the first release);
* ``now``: the tiny preset's measured recipe at the demo's batch 16, the pre-trained sensor encoder
  kept fixed with its BEV cached per frame (``train.freeze_sensor``), sensor frames decoded once
  per scene, and batches grouped by sensor frame (``data.group_by_frame``: each frame's BEV is
  reduced and attended once per batch).

Phases: data loading (index -> collated batch), sensor encoder, scene encoder, decoder, loss,
backward, optimizer step; windows/s of the whole step and the ratio now / before. ``now`` is
measured in its steady state, after one pass that decodes every scene's frames and fills the BEV
cache; that one-time cost is printed on its own line.

    .venv/bin/python benchmarks/train_throughput.py [--root demo_out/world] [--steps 12]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bevtraj.data.collate import collate_samples
from bevtraj.data.dataset import WindowDataset
from bevtraj.data.sources.base import make_source
from bevtraj.data.sources.sim import cache as sim_cache
from bevtraj.train.config import ExperimentConfig, load_config
from bevtraj.train.datamodule import FrameGroupedSampler, frame_groups
from bevtraj.train.module import BEVTrajModule, build_model
from bevtraj.train.pretrain import PretrainConfig, build_segmentation_model, save_checkpoint

BEFORE: tuple[str, ...] = (
    "model.normalize=false",
    "model.decoder.anchor=none",
    "model.decoder.goal_offset=metres",
    "model.decoder.cumulative=false",
    "model.decoder.steps_per_token=1",
    "model.encoder.pre_encoder_layers=2",
    "data.max_agents=32",
    "data.batch_size=8",
    "data.group_by_frame=false",
)


class _Timer:
    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def run(self, name: str, fn: Callable[[], Any]) -> Any:
        start = time.perf_counter()
        out = fn()
        self.seconds[name] += time.perf_counter() - start
        return out


def _batches(ds: WindowDataset, batch_size: int, seed: int, grouped: bool) -> Iterator[Any]:
    if grouped:  # the demo's order: all targets of a sensor frame one after another
        groups = frame_groups(ds)
        assert groups is not None
        order = list(FrameGroupedSampler(ds, groups, seed=seed))
    else:
        order = np.random.default_rng(seed).permutation(len(ds)).tolist()
    for i in range(0, len(order) - batch_size + 1, batch_size):
        yield [int(j) for j in order[i : i + batch_size]]


def measure(cfg: ExperimentConfig, frozen: bool, decode_every_time: bool, steps: int) -> dict[str, float]:
    """Milliseconds per phase over ``steps`` training steps (after two warm-up steps), windows/s and,
    for a frozen encoder, the seconds of the one-time pass over every frame."""
    source = make_source(cfg.data.source, root=cfg.data.root, **dict(cfg.data.options))
    ds = WindowDataset(
        source, cfg.data.train_split, max_agents=cfg.data.max_agents, sensors=True, cache_size=256
    )
    model = build_model(cfg)
    module = BEVTrajModule(model, cfg.optim, freeze_sensor=frozen)
    optimizer = module.configure_optimizers()
    module.train()
    lazy = sim_cache._LazySensors
    original = lazy.__getitem__
    if decode_every_time:  # the first release's loader: no per-scene memo of decoded frames
        lazy.__getitem__ = lambda self, t: self._read(t)  # type: ignore[method-assign]
    warmup_s = 0.0
    if frozen and module.bev_cache is not None:  # one pass: decode every frame, fill the BEV cache
        start = time.perf_counter()
        size = cfg.data.batch_size
        for i in range(0, len(ds), size):
            chunk = collate_samples([ds[j] for j in range(i, min(i + size, len(ds)))])
            module.bev_cache.bev(model.sensor_encoder, chunk)
        warmup_s = time.perf_counter() - start
    timer = _Timer()
    done = 0
    try:
        batches = _batches(ds, cfg.data.batch_size, cfg.train.seed, cfg.data.group_by_frame)
        for n, indices in enumerate(batches):
            if n == 2:
                timer = _Timer()  # the first steps warm allocators and the frozen-BEV cache misses
            if n >= steps + 2:
                break
            batch = timer.run("data loading", lambda idx=indices: collate_samples([ds[i] for i in idx]))
            bev = timer.run(
                "sensor encoder",
                lambda b=batch: (
                    module.bev_cache.bev(model.sensor_encoder, b)
                    if module.bev_cache is not None
                    else model.sensor_encoder(b)
                ),
            )
            pred = timer.run("scene encoder + decoder", lambda b=batch, v=bev: model(b, bev=v))
            losses = timer.run("loss", lambda p=pred, b=batch: model.loss(p, b))
            optimizer.zero_grad(set_to_none=True)
            timer.run("backward", lambda loss=losses["total"]: loss.backward())
            timer.run("optimizer", optimizer.step)
            done += batch.batch_size if n >= 2 else 0
    finally:
        lazy.__getitem__ = original  # type: ignore[method-assign]
    total = sum(timer.seconds.values())
    out = {k: v / steps * 1000 for k, v in timer.seconds.items()}
    out["windows/s"] = done / total
    out["one-time pass (s)"] = warmup_s
    return out


def _fresh_encoder_checkpoint(cfg: ExperimentConfig, folder: Path) -> Path:
    """A pre-training-format checkpoint of an untrained encoder (throughput needs no trained one)."""
    pre = PretrainConfig(encoder=cfg.sensor)
    path = folder / "sensor.ckpt"
    save_checkpoint(path, build_segmentation_model(pre), pre, 0, [])
    return path


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--root", default="demo_out/world", help="the demo world's cache (generated if absent)"
    )
    parser.add_argument("--steps", type=int, default=12, help="measured steps per setup")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    base = [f"data.root={args.root}"]
    with tempfile.TemporaryDirectory() as tmp:
        ckpt = _fresh_encoder_checkpoint(load_config("demo", base), Path(tmp))
        setups = {
            "before": (load_config("demo", [*base, *BEFORE]), False, True),
            "now": (
                load_config("demo", [*base, f"train.sensor_init={ckpt}", "train.freeze_sensor=true"]),
                True,
                False,
            ),
        }
        results = {
            name: measure(cfg, frozen, slow, args.steps) for name, (cfg, frozen, slow) in setups.items()
        }
    phases = [k for k in results["before"] if k not in ("windows/s", "one-time pass (s)")]
    print(f"ms per training step ({args.steps} steps, {args.threads} threads)")
    print(f"{'phase':28s} {'before':>10s} {'now':>10s}")
    for phase in phases:
        print(f"{phase:28s} {results['before'][phase]:10.1f} {results['now'].get(phase, 0.0):10.1f}")
    wb, wn = results["before"]["windows/s"], results["now"]["windows/s"]
    print(f"{'windows/s':28s} {wb:10.1f} {wn:10.1f}   now / before = {wn / wb:.2f}x")
    once = results["now"]["one-time pass (s)"]
    print(f"now: one pass decoding every frame and filling the frozen-BEV cache took {once:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
