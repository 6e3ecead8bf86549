"""``SimSource``: the embedded world as a :class:`Source`, generated into a sharded cache on first use."""

from __future__ import annotations

import multiprocessing as mp
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from bevtraj.conventions import FUTURE_STEPS, PAST_STEPS, AgentType
from bevtraj.data.schema import DataError, Scene, Window
from bevtraj.data.sources.base import Source, register_source
from bevtraj.data.sources.options import as_bool, as_int
from bevtraj.data.sources.sim.cache import SceneCache, encode_scene
from bevtraj.data.sources.sim.scene import generate_scene
from bevtraj.progress import progress as progress_bar
from bevtraj.sim.config import PRESETS, WorldConfig

SPLIT_OFFSETS: dict[str, int] = {"train": 0, "val": 1_000_000, "test": 2_000_000}
"""Seed of scene i of a split = offset + i: the splits never share a seed."""
DEFAULT_SCENES: dict[str, int] = {"train": 200, "val": 40, "test": 40}
_NAME = re.compile(r"^sim-(train|val|test)-(\d{5,})$")


def _default_root() -> Path:
    return Path(os.environ.get("BEVTRAJ_SIM_CACHE", Path.home() / ".cache" / "bevtraj" / "sim"))


def _make_shard(job: tuple[dict[str, Any], str, int, int, int, str]) -> int:
    cfg_dict, split, shard, first, count, root = job
    cfg = WorldConfig.from_dict(cfg_dict)
    cache = SceneCache(Path(root), cfg, shard_size=max(count, 1))
    arrays: dict[str, np.ndarray] = {}
    for k in range(count):
        i = first + k
        scene = generate_scene(SPLIT_OFFSETS[split] + i, cfg, name=f"sim-{split}-{i:05d}")
        arrays.update(encode_scene(scene, k))
    cache.write(split, shard, arrays)
    return count


def _world_config(config: WorldConfig | str | Mapping[str, Any] | None) -> WorldConfig:
    """The world config of the ``config`` option: a config, a preset name or a mapping of fields."""
    try:
        if config is None or isinstance(config, WorldConfig):
            return config or WorldConfig()
        if isinstance(config, str):
            return WorldConfig.preset(config)
        if isinstance(config, Mapping):
            return WorldConfig.from_dict(dict(config))
    except (TypeError, ValueError) as err:
        raise DataError(f"sim option config: {err}") from None
    raise DataError(
        f"sim option config={config!r}: must be a preset name ({', '.join(PRESETS)}) or a mapping"
    )


@register_source
class SimSource(Source):
    """The procedural multi-sensor driving world (default dataset of the demo, tests, benchmarks).

    Args:
        root: Cache folder (default ``$BEVTRAJ_SIM_CACHE`` or ``~/.cache/bevtraj/sim``).
        num_scenes: Scenes per split, e.g. ``{"train": 200, "val": 40, "test": 40}``.
        config: A ``WorldConfig``, a preset name (``default``, ``demo``, ``realistic``, ``tiny``) or a
            mapping of fields.
        workers: Processes used to generate missing shards.
        shard_size: Scenes per shard file.
        progress: Show a progress bar while generating.
    """

    name = "sim"
    splits = ("train", "val", "test")
    all_agents = True

    def __init__(
        self,
        root: str | Path | None = None,
        num_scenes: Mapping[str, int] | None = None,
        config: WorldConfig | str | Mapping[str, Any] | None = None,
        workers: int = 2,
        shard_size: int = 4,
        progress: bool = True,
    ) -> None:
        self.config: WorldConfig = _world_config(config)
        self.bev_extent_m = self.config.bev_range_m
        if num_scenes is not None and not isinstance(num_scenes, Mapping):
            raise DataError(f"sim option num_scenes={num_scenes!r}: must map splits to scene counts")
        counts = dict(DEFAULT_SCENES)
        for split, n in (num_scenes or {}).items():
            if split not in self.splits:
                raise DataError(
                    f"sim option num_scenes: unknown split {split!r}; splits: {', '.join(self.splits)}"
                )
            counts[split] = as_int(self.name, f"num_scenes.{split}", n, 0, 999_999)
        self.num_scenes = counts
        self.workers = as_int(self.name, "workers", workers, 1)
        self.progress = as_bool(self.name, "progress", progress)
        shard_size = as_int(self.name, "shard_size", shard_size, 1)
        folder = Path(root) if root is not None else _default_root()
        if folder.exists() and not folder.is_dir():
            raise DataError(f"sim cache root {folder} is a file, not a folder")
        self.cache = SceneCache(folder, self.config, shard_size)
        self._ready: set[str] = set()

    def scene_names(self, split: str) -> list[str]:
        self.check_split(split)
        return [f"sim-{split}-{i:05d}" for i in range(self.num_scenes[split])]

    def ensure(self, split: str) -> None:
        """Generate every missing shard of ``split`` (in parallel, with a progress bar)."""
        self.check_split(split)
        if split in self._ready:
            return
        n, size = self.num_scenes[split], self.cache.shard_size
        jobs = []
        for shard in range((n + size - 1) // size):
            if not self.cache.has(split, shard):
                count = size  # whole shards, so a shard's content never depends on num_scenes
                jobs.append(
                    (self.config.to_dict(), split, shard, shard * size, count, str(self.cache.folder.parent))
                )
        if jobs:
            total = sum(j[4] for j in jobs)
            bar = progress_bar(total=total, desc=f"sim {split} scenes", unit="scene", enabled=self.progress)
            if self.workers == 1 or len(jobs) == 1:
                for job in jobs:
                    bar.update(_make_shard(job))
            else:
                ctx = mp.get_context("fork" if os.name == "posix" else "spawn")
                with ctx.Pool(min(self.workers, len(jobs))) as pool:
                    for done in pool.imap_unordered(_make_shard, jobs):
                        bar.update(done)
            bar.close()
        self._ready.add(split)

    def prepare(self, split: str) -> None:
        """Generate the split's missing shards (:meth:`ensure`)."""
        self.ensure(split)

    def load_scene(self, name: str) -> Scene:
        m = _NAME.match(name)
        if m is None:
            raise DataError(f"sim source: bad scene name {name!r} (expected sim-<split>-<index>)")
        split, index = m.group(1), int(m.group(2))
        if index >= self.num_scenes[split]:
            raise DataError(f"sim source: {name!r} is beyond the {self.num_scenes[split]} {split} scenes")
        shard, _k = self.cache.shard_of(index)
        if not self.cache.has(split, shard):
            self.ensure(split)
        return self.cache.read(split, index)

    def windows(self, scene: Scene, split: str) -> list[Window]:
        """Moving vehicles and cyclists near the ego, annotated at "now" and over the whole 6 s
        future (any annotated past, as the real-data sources ask), plus the ego."""
        self.check_split(split)
        return select_windows(scene, self.config)


def select_windows(scene: Scene, cfg: WorldConfig) -> list[Window]:
    """The sim target selection at every sensor step (see :meth:`SimSource.windows`).

    A target is a vehicle or cyclist (not the ego) annotated at "now" and at all 60 future steps,
    its past may be partial (the rule of ``bevtraj.data.targets.select_windows`` that the
    nuScenes and ScenarioNet sources use, with ``min_past_valid=1``); inside the BEV square around
    the ego; moving at least ``cfg.min_target_displacement_m`` from its first annotated past step
    to its last future step. The ``cfg.max_targets_per_step`` nearest to the ego are kept.

    Args:
        scene: A sim scene.
        cfg: Its world config (BEV range, targets per step, ego target).

    Returns:
        Windows, ordered by step then distance to the ego.
    """
    steps = sorted(scene.sensors) or list(cfg.sensor_steps())
    out = []
    kinds = np.isin(scene.agent_types, [AgentType.VEHICLE, AgentType.CYCLIST])
    e = scene.ego_index
    valid = np.asarray(scene.valid, dtype=bool)
    rows = np.arange(scene.num_agents)
    for t in steps:
        lo, hi = t - (PAST_STEPS - 1), t + FUTURE_STEPS
        if lo < 0 or hi >= scene.num_steps:
            continue
        full = valid[:, t] & np.all(valid[:, t + 1 : hi + 1], axis=1)
        start = lo + np.argmax(valid[:, lo : t + 1], axis=1)  # first annotated past step
        disp = np.linalg.norm(scene.positions[:, hi] - scene.positions[rows, start], axis=1)
        c, s = np.cos(scene.headings[e, t]), np.sin(scene.headings[e, t])
        rel = scene.positions[:, t] - scene.positions[e, t]
        ex, ey = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
        near = (np.abs(ex) < cfg.bev_range_m) & (np.abs(ey) < cfg.bev_range_m)
        cand = np.flatnonzero(kinds & full & near & (disp >= cfg.min_target_displacement_m))
        cand = cand[cand != e]
        cand = cand[np.argsort(np.hypot(ex[cand], ey[cand]), kind="stable")][: cfg.max_targets_per_step]
        if cfg.include_ego_target and full[e]:
            out.append(Window(scene.name, t, e))
        out += [Window(scene.name, t, int(a)) for a in cand]
    return out
