"""A torch ``Dataset`` of prediction windows over any :class:`~bevtraj.data.sources.base.Source`."""

from __future__ import annotations

import warnings
from collections import OrderedDict
from typing import Any

from torch.utils.data import Dataset
from tqdm import tqdm

from bevtraj.conventions import MAX_AGENTS
from bevtraj.data.schema import DataError, Sample, Scene, Window
from bevtraj.data.sources.base import Source
from bevtraj.data.targets import ego_windows
from bevtraj.data.windows import make_sample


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
        ego_targets: Also predict the ego at every frame of the source's windows where it has a
            full future (:func:`bevtraj.data.targets.ego_windows`).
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
        ego_targets: bool = False,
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
        for name in tqdm(names, desc=f"indexing {source.name}/{split}", unit="scene", disable=not progress):
            try:
                scene = self._load(name)
                windows = source.windows(scene, split)
                self.windows.extend(windows)
                if ego_targets:
                    self.windows.extend(ego_windows(scene, windows))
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
