"""A torch ``Dataset`` of prediction windows over any :class:`~bevtraj.data.sources.base.Source`."""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Collection
from typing import Any

from torch.utils.data import Dataset

from bevtraj.conventions import MAX_AGENTS
from bevtraj.data.inputs import INPUTS, describe, inputs_at, keep_sensor_inputs
from bevtraj.data.map_crop import VectorMapConfig
from bevtraj.data.schema import DataError, Sample, Scene, Window
from bevtraj.data.sources.base import Source
from bevtraj.data.targets import ego_windows
from bevtraj.data.vector_map import scene_map_of
from bevtraj.data.windows import make_sample
from bevtraj.lru import LRUCache
from bevtraj.progress import progress as progress_bar

FrameKey = tuple[str, int]
"""A sensor frame: (scene name, time index of "now")."""


class WindowDataset(Dataset[Sample]):
    """Every window of a split, as :class:`Sample` objects (collate with ``collate_samples``).

    The window index is built once: each scene of the split is loaded and the source's target
    selection lists its windows. Scenes that fail with :class:`DataError` are skipped and reported
    in one warning (``skipped`` keeps the messages); when every scene fails, the split is refused.
    Windows that lack an input of ``require`` at "now" (:mod:`bevtraj.data.inputs`) are selected out
    and counted in one warning (``unserved`` keeps the count); when none is left, the split is
    refused. Loaded scenes are kept in a small LRU cache.

    Args:
        source: The dataset adapter.
        split: Split name (checked by the source).
        max_agents: Agent slots per sample (N).
        sensors: Attach sensor inputs (LiDAR, cameras) to the samples.
        cache_size: Number of scenes kept in memory (>= 1).
        progress: Show a progress bar while the index is built.
        require: Inputs the model reads at "now" (``lidar``, ``cameras``, ``bev_labels``); samples
            then carry only the sensor inputs named here.
        ego_targets: Also predict the ego at every frame of the source's windows where it has a
            full future (:func:`bevtraj.data.targets.ego_windows`).
        memoize: Keep every sample once built (per process): a small split is then built once,
            not once per epoch. Samples are never modified (collation copies), so this is safe.
        vector_map: Attach each window's vector-map crop (``Sample.map_*``) as this config says;
            None (the default) attaches none. A scene whose map cannot be built (none stored, a
            map file missing) is skipped like a scene with bad data.

    Raises:
        DataError: No scene of the split could be read, or no window offers the required inputs.
    """

    def __init__(
        self,
        source: Source,
        split: str,
        *,
        max_agents: int = MAX_AGENTS,
        sensors: bool = True,
        cache_size: int = 8,
        progress: bool = False,
        require: Collection[str] = (),
        ego_targets: bool = False,
        memoize: bool = False,
        vector_map: VectorMapConfig | None = None,
    ) -> None:
        self._cache: LRUCache[str, Scene] = LRUCache(cache_size, name="cache_size")
        unknown = sorted(set(require) - set(INPUTS))
        if unknown:
            raise ValueError(f"require: unknown inputs {unknown}; known: {', '.join(INPUTS)}")
        self.source = source
        self.split = split
        self.max_agents = max_agents
        self.sensors = sensors
        self.require = frozenset(require)
        self.vector_map = vector_map
        self._samples: dict[int, Sample] | None = {} if memoize else None
        self.windows: list[Window] = []
        self.skipped: list[str] = []
        self.unserved = 0
        lacking: Counter[str] = Counter()
        names = source.scene_names(split)
        bar = progress_bar(names, desc=f"indexing {source.name}/{split}", unit="scene", enabled=progress)
        for name in bar:
            try:
                scene = self._load(name)
                if vector_map is not None and scene_map_of(scene) is None:
                    raise DataError(f"scene {name!r}: no vector map ({source.name} scenes carry none here)")
                windows = source.windows(scene, split)
                if ego_targets:
                    windows = windows + ego_windows(scene, windows)
            except DataError as err:
                self.skipped.append(str(err))
                continue
            self.windows.extend(self._servable(scene, windows, lacking))
        where = f"{source.name}/{split}"
        if self.skipped:
            listed = "; ".join(self.skipped[:5]) + ("; ..." if len(self.skipped) > 5 else "")
            if len(self.skipped) == len(names):
                raise DataError(f"{where}: none of its {len(names)} scenes could be read: {listed}")
            warnings.warn(
                f"WindowDataset {where}: skipped {len(self.skipped)} of {len(names)} "
                f"scenes with bad data: {listed}",
                stacklevel=2,
            )
        if self.unserved:
            self._report_unserved(where, lacking)

    def _servable(self, scene: Scene, windows: list[Window], lacking: Counter[str]) -> list[Window]:
        """The windows of ``scene`` whose "now" offers every required input; counts the others."""
        if not self.require:
            return windows
        have: dict[int, frozenset[str]] = {}
        kept = []
        for window in windows:
            t = window.time_index
            if t not in have:
                have[t] = inputs_at(scene, t)
            missing = self.require - have[t]
            if missing:
                self.unserved += 1
                lacking.update(missing)
            else:
                kept.append(window)
        return kept

    def _report_unserved(self, where: str, lacking: Counter[str]) -> None:
        total = self.unserved + len(self.windows)
        counts = ", ".join(f"{lacking[name]} without {name}" for name in INPUTS if lacking[name])
        need = f"the model reads {describe(self.require)} at 'now'"
        if not self.windows:
            raise DataError(
                f"{where}: none of its {total} windows can be served: {need} ({counts}); use data "
                "with those inputs or a model that does not read them"
            )
        warnings.warn(
            f"WindowDataset {where}: selected out {self.unserved} of {total} windows: {need} ({counts})",
            stacklevel=3,
        )

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, index: int) -> Sample:
        if self._samples is not None and index in self._samples:
            return self._samples[index]
        window = self.windows[index]
        scene = self._load(window.scene)
        sample = make_sample(scene, window, self.max_agents, sensors=self.sensors, vector_map=self.vector_map)
        sample = keep_sensor_inputs(sample, self.require) if self.require else sample
        if self._samples is not None:
            self._samples[index] = sample
        return sample

    def with_sensors(self) -> WindowDataset:
        """The same windows (same order, same index) with their sensor inputs attached.

        Shares this dataset's decoded scenes and builds its samples afresh (never memoized), so a
        split indexed without sensors can read a frame's sensors once without being indexed again.
        """
        view = WindowDataset.__new__(WindowDataset)  # not copy.copy: __getstate__ drops the scenes
        view.__dict__.update(self.__dict__)
        view.sensors = True
        view._samples = None
        return view

    def _load(self, name: str) -> Scene:
        scene = self._cache.get(name)
        if scene is None:
            scene = self.source.load_scene(name)
            self._cache.put(name, scene)
        return scene

    @property
    def cache_size(self) -> int:
        """Number of scenes kept in memory."""
        return self._cache.capacity

    def __getstate__(self) -> dict[str, Any]:
        # DataLoader workers get the index, not the parent's cached scenes.
        state = self.__dict__.copy()
        state["_cache"] = LRUCache(self.cache_size)
        state["_samples"] = None if self._samples is None else {}
        return state
