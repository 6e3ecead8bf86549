"""Benchmark of the embedded world (not a test): generation speed with sensors on 2 processes,
bytes per cached sample, and the constant-velocity baseline's error on straight roads versus
curves and junctions (evidence that the future depends on the road).

    python benchmarks/sim_world.py --scenes 24 --preset demo --workers 2
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from bevtraj.conventions import DT, FUTURE_STEPS
from bevtraj.data.sources.sim.source import SimSource
from bevtraj.sim.config import WorldConfig


def _cv_fde(scene, window) -> tuple[float, str]:
    """Constant-velocity final displacement error and the road class of the window's future."""
    a, t = window.target_index, window.time_index
    p = scene.positions[a]
    # A target may be annotated from "now" on only (visibility labels): then no velocity.
    vel = (p[t] - p[t - 1]) / DT if scene.valid[a, t - 1] else np.zeros(2)
    pred = p[t] + vel * FUTURE_STEPS * DT
    fde = float(np.linalg.norm(pred - p[t + FUTURE_STEPS]))
    h = np.unwrap(scene.headings[a, t : t + FUTURE_STEPS + 1])
    turn = float(np.abs(h - h[0]).max())
    return fde, ("straight" if turn < np.deg2rad(5) else "curve/junction")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scenes", type=int, default=24)
    parser.add_argument("--preset", default="demo")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    cfg = WorldConfig.preset(args.preset)
    with tempfile.TemporaryDirectory() as tmp:
        src = SimSource(
            root=tmp, num_scenes={"train": args.scenes, "val": 0, "test": 0}, config=cfg, workers=args.workers
        )
        t0 = time.perf_counter()
        src.ensure("train")
        gen_s = time.perf_counter() - t0
        names = src.scene_names("train")
        size = sum(f.stat().st_size for f in Path(tmp).rglob("*.npz"))
        n_gen = len(list(Path(tmp).rglob("*.npz"))) * src.cache.shard_size
        samples, errors = 0, {"straight": [], "curve/junction": []}
        t1 = time.perf_counter()
        for name in names:
            scene = src.load_scene(name)
            for w in src.windows(scene, "train"):
                samples += 1
                _ = scene.sensors[w.time_index]
                fde, kind = _cv_fde(scene, w)
                errors[kind].append(fde)
        read_s = time.perf_counter() - t1
    per_scene_samples = samples / len(names)
    print(f"preset {args.preset} | {args.workers} workers | {n_gen} scenes generated in {gen_s:.1f} s")
    print(
        f"generation: {n_gen / gen_s:.2f} scenes/s, {n_gen * per_scene_samples / gen_s:.1f} samples/s "
        f"({per_scene_samples:.1f} windows per scene)"
    )
    print(f"cache: {size / 1e6:.1f} MB, {size / max(n_gen * per_scene_samples, 1) / 1e3:.1f} kB per sample")
    print(f"reading: {samples / read_s:.1f} windows/s (scene + sensor frame decode)")
    for kind, errs in errors.items():
        if errs:
            e = np.asarray(errs)
            print(f"CV minFDE@6s {kind:15s}: mean {e.mean():.2f} m, median {np.median(e):.2f} m (n={len(e)})")


if __name__ == "__main__":
    main()
