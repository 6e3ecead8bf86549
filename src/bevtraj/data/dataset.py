"""A torch ``Dataset`` of prediction windows over any :class:`~bevtraj.data.sources.base.Source`."""

from __future__ import annotations

import warnings
from collections import OrderedDict
from typing import Any

from torch.utils.data import Dataset

from bevtraj.conventions import MAX_AGENTS
from bevtraj.data.schema import DataError, Sample, Scene, Window
from bevtraj.data.sources.base import Source
from bevtraj.data.windows import make_sample
from bevtraj.progress import progress as progress_bar


class WindowDataset(Dataset[Sample]):
    """Every window of a split, as :class:`Sample` objects (collate with ``collate_samples``).

    The window index is built once: each scene of the split is loaded and the source's target
    selection lists its windows. Scenes that fail with :class:`DataError` are skipped and reported
    in one warning (``skipped`` keeps the messages). Loaded scenes are kept in a small LRU cache.

    Args:
        source: The dataset adapter.
        split: Split name (checked by the source).
        max_agents: Agent slots per sample (N).
        sensors: Attach sensor inputs (LiDAR, cameras) to the samples.
        cache_size: Number of scenes kept in memory (>= 1).
        progress: Show a progress bar while the index is built.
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
    ) -> None:
        if cache_size < 1:
            raise ValueError(f"cache_size must be >= 1, got {cache_size}")
        self.source = source
        self.split = split
        self.max_agents = max_agents
        self.sensors = sensors
        self.cache_size = cache_size
        self._cache: OrderedDict[str, Scene] = OrderedDict()
        self.windows: list[Window] = []
        self.skipped: list[str] = []
        names = source.scene_names(split)
        bar = progress_bar(names, desc=f"indexing {source.name}/{split}", unit="scene", enabled=progress)
        for name in bar:
            try:
                scene = self._load(name)
                self.windows.extend(source.windows(scene, split))
            except DataError as err:
                self.skipped.append(str(err))
        if self.skipped:
            listed = "; ".join(self.skipped[:5]) + ("; ..." if len(self.skipped) > 5 else "")
            warnings.warn(
                f"WindowDataset {source.name}/{split}: skipped {len(self.skipped)} of {len(names)} "
                f"scenes with bad data: {listed}",
                stacklevel=2,
            )

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, index: int) -> Sample:
        window = self.windows[index]
        return make_sample(self._load(window.scene), window, self.max_agents, sensors=self.sensors)

    def _load(self, name: str) -> Scene:
        scene = self._cache.get(name)
        if scene is not None:
            self._cache.move_to_end(name)
            return scene
        scene = self.source.load_scene(name)
        self._cache[name] = scene
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return scene

    def __getstate__(self) -> dict[str, Any]:
        # DataLoader workers get the index, not the parent's cached scenes.
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()
        return state
