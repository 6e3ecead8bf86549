"""The pre-training frame loader: one sample per sensor frame, scenes decoded once with a large cache."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from bevtraj.data.sources.sim.source import SimSource
from bevtraj.train.pretrain import frame_loader

WORLD: dict[str, Any] = {"num_scenes": {"train": 2, "val": 0, "test": 0}, "config": "demo", "workers": 1}


def _scene_loads(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, cache_size: int) -> tuple[int, int]:
    loads = []
    original = SimSource.load_scene

    def counting(self: SimSource, name: str) -> Any:
        loads.append(name)
        return original(self, name)

    monkeypatch.setattr(SimSource, "load_scene", counting)
    loader = frame_loader(
        "sim", tmp_path, "train", 4, shuffle=True, source_options=WORLD, progress=False, cache_size=cache_size
    )
    frames = 0
    for _epoch in range(2):
        for batch in loader:
            frames += batch.batch_size
            assert len(set(zip(batch.scenes, batch.time_indices, strict=True))) == batch.batch_size
    return len(loads), frames


def test_a_cache_that_holds_the_split_decodes_each_scene_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    loads, frames = _scene_loads(tmp_path, monkeypatch, cache_size=2)
    assert loads == 2  # indexing decoded both; two shuffled epochs read them from the cache
    small, frames_again = _scene_loads(tmp_path, monkeypatch, cache_size=1)
    assert frames_again == frames and small > loads  # one slot: the shuffled frames decode again
