"""WindowDataset over a small in-memory Source: index, bad scenes, LRU cache, DataLoader."""

from __future__ import annotations

import numpy as np
import pytest
from torch.utils.data import DataLoader

from bevtraj.conventions import AgentType
from bevtraj.data.collate import collate_samples
from bevtraj.data.dataset import WindowDataset
from bevtraj.data.schema import DataError, Sample, Scene, Window
from bevtraj.data.sources.base import Source
from bevtraj.data.targets import select_windows

T = 90


def straight_scene(name: str, n_agents: int = 3) -> Scene:
    t = np.arange(T) * 0.1
    pos = np.stack([np.stack((5.0 * k + 3.0 * t, 2.0 * k + 0 * t), -1) for k in range(n_agents)])
    return Scene(
        name=name,
        source="memory",
        timestamps=t,
        agent_ids=tuple(f"{name}-{k}" for k in range(n_agents)),
        agent_types=np.zeros(n_agents, dtype=np.int64),
        sizes=np.ones((n_agents, 3)),
        positions=pos,
        headings=np.zeros((n_agents, T)),
        valid=np.ones((n_agents, T), bool),
        ego_index=0,
        keyframe=np.ones(T, bool),
    )


class MemorySource(Source):
    name = "memory"
    splits = ("all",)

    def __init__(self, broken: tuple[str, ...] = ()) -> None:
        self.broken = broken
        self.loads: list[str] = []

    def scene_names(self, split: str) -> list[str]:
        self.check_split(split)
        return ["a", "b", "c"]

    def load_scene(self, name: str) -> Scene:
        self.loads.append(name)
        if name in self.broken:
            raise DataError(f"/data/{name}.pkl: truncated or corrupt pickle")
        return straight_scene(name)

    def windows(self, scene: Scene, split: str) -> list[Window]:
        return select_windows(scene, types=(AgentType.VEHICLE,), stride=10, include_ego=True)


def test_index_getitem_and_loader() -> None:
    source = MemorySource()
    ds = WindowDataset(source, "all", max_agents=4, cache_size=2)
    # Full future needs now + 60 < 90: now in 0, 10, 20 -> 3 times x 3 agents x 3 scenes.
    assert len(ds) == 27
    assert ds.windows[0] == Window("a", 0, 0)
    sample = ds[5]
    assert isinstance(sample, Sample)
    w = ds.windows[5]
    assert sample.scene == w.scene and sample.time_index == w.time_index
    assert sample.target_id == f"{w.scene}-{w.target_index}" and sample.agents_past.shape[0] == 4
    batches = list(DataLoader(ds, batch_size=10, collate_fn=collate_samples))
    assert [b.batch_size for b in batches] == [10, 10, 7]
    assert sum(len(b.sample_ids) for b in batches) == 27


def test_bad_scenes_skipped_with_one_warning_naming_the_file() -> None:
    with pytest.warns(UserWarning, match=r"skipped 1 of 3 scenes.*/data/b\.pkl"):
        ds = WindowDataset(MemorySource(broken=("b",)), "all")
    assert len(ds) == 18 and {w.scene for w in ds.windows} == {"a", "c"}
    assert len(ds.skipped) == 1 and "b.pkl" in ds.skipped[0]


def test_lru_cache_bounds_scene_loads() -> None:
    source = MemorySource()
    ds = WindowDataset(source, "all", cache_size=1)
    assert source.loads == ["a", "b", "c"]
    for i in range(9):  # all windows of scene "a"
        ds[i]
    assert source.loads.count("a") == 2  # evicted once by the index build, then cached
    ds[9]
    ds[0]
    assert source.loads[-2:] == ["b", "a"]
    with pytest.raises(DataError, match="no split"):
        WindowDataset(source, "val")
    with pytest.raises(ValueError, match="cache_size"):
        WindowDataset(source, "all", cache_size=0)


def test_memoized_samples_are_built_once_and_equal_fresh_ones() -> None:
    import pickle

    source = MemorySource()
    memo = WindowDataset(source, "all", max_agents=4, cache_size=1, memoize=True)
    fresh = WindowDataset(MemorySource(), "all", max_agents=4, cache_size=1)
    loads = len(source.loads)
    first = [memo[i] for i in range(len(memo))]
    assert len(source.loads) > loads  # built from scenes once
    loads = len(source.loads)
    again = [memo[i] for i in range(len(memo))]
    assert len(source.loads) == loads and all(a is b for a, b in zip(first, again, strict=True))
    for i in (0, 13, 26):
        np.testing.assert_array_equal(memo[i].agents_past, fresh[i].agents_past)
        np.testing.assert_array_equal(memo[i].agents_future, fresh[i].agents_future)
    collate_samples(first[:4]).agents_past.zero_()  # collation copies: the memo stays intact
    np.testing.assert_array_equal(memo[0].agents_past, fresh[0].agents_past)
    copy = pickle.loads(pickle.dumps(memo))  # a DataLoader worker starts with an empty memo
    assert copy._samples == {}


def test_a_sensor_view_shares_the_index_and_the_scenes_but_not_the_memo() -> None:
    source = MemorySource()
    plain = WindowDataset(source, "all", max_agents=4, sensors=False, cache_size=8, memoize=True)
    built = plain[0]
    loads = len(source.loads)
    view = plain.with_sensors()
    assert view.sensors and not plain.sensors
    assert view.windows == plain.windows and len(view) == len(plain)
    sample = view[0]
    assert len(source.loads) == loads  # the decoded scene is shared, not loaded again
    assert sample is not built and plain[0] is built  # a fresh sample; the memo keeps its own
    np.testing.assert_array_equal(sample.agents_past, built.agents_past)
    assert view[0] is not sample  # the view never memoizes


def test_select_windows_rules() -> None:
    scene = straight_scene("s", n_agents=4)
    valid = scene.valid.copy()
    valid[1, :25] = False  # agent 1 appears at step 25
    valid[2, 70:] = False  # agent 2 leaves at step 70
    types = scene.agent_types.copy()
    types[3] = int(AgentType.PEDESTRIAN)
    keyframe = np.arange(T) % 5 == 0
    positions = scene.positions.copy()
    positions[2] = positions[2, :1]  # agent 2 is parked
    s = Scene(
        **{
            **scene.__dict__,
            "valid": valid,
            "agent_types": types,
            "keyframe": keyframe,
            "positions": positions,
        }
    )
    got = select_windows(s, stride=1)
    # Agent 0 is the ego (excluded); 3 is a pedestrian; 1 needs now >= 25; 2 needs now + 60 < 70.
    assert {(w.time_index, w.target_index) for w in got} == {(t, 1) for t in range(25, 30)} | {
        (t, 2) for t in range(0, 10)
    }
    assert [w.time_index for w in got] == sorted(w.time_index for w in got)
    kf = select_windows(s, keyframes_only=True)
    assert {(w.time_index, w.target_index) for w in kf} == {(25, 1), (0, 2), (5, 2)}
    assert {(w.time_index, w.target_index) for w in select_windows(s, keyframes_only=True, stride=2)} == {
        (0, 2)
    }
    assert {(w.time_index, w.target_index) for w in select_windows(s, min_past_valid=3)} == {
        (t, 1) for t in range(27, 30)
    } | {(t, 2) for t in range(2, 10)}
    assert {w.target_index for w in select_windows(s, min_moving_distance=5.0)} == {1}
    both = select_windows(s, types=(AgentType.VEHICLE, AgentType.PEDESTRIAN), include_ego=True)
    assert {w.target_index for w in both} == {0, 1, 2, 3}
    partial = select_windows(s, require_full_future=False, min_future_valid=30)
    assert max(w.time_index for w in partial if w.target_index == 2) == 39
