"""Write the README's pictures of the Python API section (docs/images/viz_*.png).

Usage: ``python scripts/readme_pictures.py [--out docs/images] [--work DIR] [--steps 60]
[--sensor-mode lidar]``

Generates a small embedded world (demo sensors: 6 train / 2 val scenes), trains the tiny BEVTraj
with the LiDAR-only sensor encoder (``--sensor-mode``; ``fused`` adds the cameras, about five times
slower per step on a CPU) for ``--steps`` optimizer steps only, and draws, for the first val scene at
its first sensor step, the window picture of the agent near the ego that moves most, the joint worlds
of every agent and that window's BEV channels. The model is barely trained: the pictures show what
the tools draw, not what a trained BEVTraj predicts.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import torch

import bevtraj
from bevtraj.train.config import load_config
from bevtraj.train.predictor import source_for
from bevtraj.train.trainer import fit
from bevtraj.viz.explain import explain_scene


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/images"))
    parser.add_argument(
        "--work", type=Path, default=None, help="world and run folder (default: a temporary one)"
    )
    parser.add_argument("--steps", type=int, default=60, help="optimizer steps of training")
    parser.add_argument("--sensor-mode", default="lidar", choices=("lidar", "fused", "camera"))
    args = parser.parse_args(argv)
    torch.set_num_threads(2)
    work = args.work or Path(tempfile.mkdtemp(prefix="bevtraj-readme-"))
    cfg = load_config(
        "tiny",
        [
            f"sensor.mode={args.sensor_mode}",
            f"data.root={work / 'world'}",
            "data.options.config=demo",
            "data.options.num_scenes={train: 6, val: 2, test: 0}",
            "data.options.workers=2",
            "data.max_val_samples=16",
            f"train.max_steps={args.steps}",
            "train.max_epochs=1000",
            "train.num_sanity_val_steps=0",
            "train.val_every_n_epochs=1000",
            f"train.out_dir={work / 'runs'}",
            "train.name=readme",
        ],
    )
    result = fit(cfg, loggers=False)
    predictor = bevtraj.load(result.last_checkpoint)
    source, split = source_for(predictor)
    scene = source.load_scene(source.scene_names(split)[0])
    trained = f"tiny BEVTraj ({args.sensor_mode}) after {result.module.global_step} training steps"
    pictures = explain_scene(predictor, scene, args.out, trained)
    for path in pictures:
        print(f"{path}: {path.stat().st_size / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
