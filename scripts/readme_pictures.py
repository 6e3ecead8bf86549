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

import numpy as np
import torch

import bevtraj
from bevtraj.commands.viz import default_time
from bevtraj.train.config import load_config
from bevtraj.train.predictor import source_for
from bevtraj.train.trainer import fit
from bevtraj.viz.channels import plot_channels
from bevtraj.viz.window import plot_window
from bevtraj.viz.worlds import plot_worlds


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
    t = default_time(scene, predictor)
    batch = predictor.scene_batch(scene, t)
    pred = predictor.predict(batch)
    bev = predictor.bev(batch)
    assert bev is not None
    future = batch.agents_future[:, 0, :, :2]
    range_m = predictor.config.model.bev_range_m
    near = batch.target_to_ego[:, :2].norm(dim=-1) < 0.5 * range_m
    moved = (future[:, -1] - future[:, 0]).norm(dim=-1) * batch.agents_future_valid[:, 0].all(-1) * near
    index = int(np.argmax(moved.numpy()))
    trained = f"tiny BEVTraj ({args.sensor_mode}) after {result.module.global_step} training steps"
    pictures = [
        plot_window(
            batch,
            index,
            pred,
            args.out / "viz_window.png",
            bev=bev,
            range_m=range_m,
            title=f"{batch.sample_ids[index]} ({trained})",
        ).path,
        plot_worlds(batch, pred, args.out / "viz_worlds.png", range_m=range_m).path,
        plot_channels(
            bev[index].numpy(),
            args.out / "viz_channels.png",
            range_m=range_m,
            title=f"BEV channels of {batch.sample_ids[index]} ({trained})",
        ).path,
    ]
    for path in pictures:
        print(f"{path}: {path.stat().st_size / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
