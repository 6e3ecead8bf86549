"""Accuracy benchmark: the demo's comparison on a larger world, by steps (under 60 min, 2 CPU cores).

Generates a larger embedded world (300 train / 60 val scenes), pre-trains the sensor encoder as the
demo does (two epochs of its frames, one frame a step, plain BCE), trains the plain MLP (6,000 steps
of 32), the HD-map baseline (map within +-50 m of the ego, 3,000 steps of 32), the trajectory-only
BEVTraj and BEVTraj (LiDAR + cameras, the pre-trained encoder kept fixed) for 3,000 steps of 16
each, with the demo's recipe, and BEVTraj on the ground-truth label raster as its BEV (the upper
bound of what a perfect segmentation would give), then scores them beside constant velocity and
CTRV on the held-out val split. Every budget is a number of optimizer steps, so a seed gives the
same table on the same kind of CPU. Writes results.md / results.json / learning curves under
``--out`` and prints the measured ratios against the targets:

* BEVTraj minFDE10 <= 0.25x constant velocity and <= 0.75x trajectory-only,
* BEVTraj minFDE1 <= 0.65x constant velocity.

    .venv/bin/python benchmarks/accuracy.py [--out bench_out/accuracy] [key=value ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from bevtraj.commands.demo import add_pretrain_epochs_argument, pretrain_plan, run_comparison

WORLD: tuple[str, ...] = (
    "data.options.num_scenes.train=300",
    "data.options.num_scenes.val=60",
    "data.cache_size=400",
    "data.max_val_samples=400",
)
STEPS = 3000
BEVTRAJ: tuple[str, ...] = (
    f"train.max_steps={STEPS}",
    f"optim.schedule_steps={STEPS}",
    "optim.warmup_steps=50",
    "train.val_every_n_steps=500",
)
MLP_STEPS = 6000
MLP: tuple[str, ...] = (
    f"train.max_steps={MLP_STEPS}",
    f"optim.schedule_steps={MLP_STEPS}",
    "train.val_every_n_steps=500",
)
HDMAP_STEPS = 3000
HDMAP: tuple[str, ...] = (
    f"train.max_steps={HDMAP_STEPS}",
    f"optim.schedule_steps={HDMAP_STEPS}",
    "train.val_every_n_steps=500",
)
WALL_BUDGET_S = 60 * 60  # the bound for this benchmark on two idle CPU cores
TARGETS: tuple[tuple[str, str, float], ...] = (
    ("minFDE10", "constant velocity", 0.25),
    ("minFDE10", "trajectory-only", 0.75),
    ("minFDE1", "constant velocity", 0.65),
)


def main() -> int:
    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=formatter)
    parser.add_argument("--out", type=Path, default=Path("bench_out/accuracy"))
    add_pretrain_epochs_argument(parser)
    parser.add_argument("overrides", nargs="*", metavar="key=value", help="extra overrides (every model)")
    args = parser.parse_args()
    payload = run_comparison(
        args.out,
        "demo",
        [*WORLD, *args.overrides],
        plots=8,
        pretrain=pretrain_plan(args),
        upper_bound=True,
        bevtraj_overrides=BEVTRAJ,
        mlp_overrides=MLP,
        hdmap_overrides=HDMAP,
        wall_budget_s=WALL_BUDGET_S,
        # The label-raster run trains beside the sensor lane, so that lane also takes the HD map.
        sensor_lane=("HD map (50 m)",),
    )
    scores = payload["scores"]
    bev = scores["BEVTraj"]
    print("\nmeasured vs target")
    for metric, other, target in TARGETS:
        ratio = bev[metric] / scores[other][metric]
        verdict = "met" if ratio <= target else "NOT met"
        print(f"  {metric} BEVTraj / {other} = {ratio:.3f} (target <= {target:.2f}: {verdict})")
    for other in [k for k in scores if k == "MLP" or k.startswith("HD map")]:
        for metric in ("minFDE1", "minFDE10"):
            verdict = "ahead" if bev[metric] < scores[other][metric] else "NOT ahead"
            print(f"  {metric} BEVTraj {bev[metric]:.3f} vs {other} {scores[other][metric]:.3f}: {verdict}")
    best = min(scores, key=lambda name: scores[name]["MissRate"])
    print(f"  lowest Miss Rate: {best} ({scores[best]['MissRate']:.3f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
