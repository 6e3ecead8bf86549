"""SimSource: registry, on-disk cache round trip, disjoint split seeds, target selection."""

from __future__ import annotations

import os

import numpy as np
import pytest

from bevtraj.conventions import FUTURE_STEPS, PAST_STEPS, AgentType
from bevtraj.data.schema import DataError
from bevtraj.data.sources.base import make_source, source_options
from bevtraj.data.sources.sim.scene import sensor_frame
from bevtraj.lru import LRUCache
from bevtraj.sim.world import build_world


@pytest.fixture(scope="module")
def source(tmp_path_factory, tiny_config):
    root = tmp_path_factory.mktemp("simcache")
    return make_source(
        "sim",
        root=root,
        num_scenes={"train": 2, "val": 1, "test": 0},
        config=tiny_config,
        workers=1,
        shard_size=1,
        progress=False,
    )


def test_cache_round_trip_matches_generation(source, tiny_config) -> None:
    scene = source.load_scene("sim-train-00001")
    world = build_world(1, tiny_config)  # train scene i has seed i
    # The scene carries the annotations (visible steps only), a subset of the true tracks.
    np.testing.assert_array_equal(scene.valid, world.labels.valid)
    assert not (scene.valid & ~world.tracks.valid).any()
    assert scene.valid[scene.ego_index].all()
    # Positions are the labels: the true ones plus the annotators' error (``label_jitter_m``).
    np.testing.assert_allclose(scene.positions[scene.valid], world.labels.positions[scene.valid])
    true = world.tracks.positions + world.labels.jitter
    np.testing.assert_allclose(scene.positions[scene.valid], true[scene.valid])
    np.testing.assert_array_equal(scene.positions[~scene.valid], 0.0)
    np.testing.assert_array_equal(scene.keyframe, world.labels.keyframe)
    t = tiny_config.sensor_steps()[0]
    frame = scene.sensors[t]
    fresh = sensor_frame(world, t)
    assert frame.lidar.shape == fresh.lidar.shape
    np.testing.assert_allclose(frame.lidar[:, :3], fresh.lidar[:, :3], atol=0.006)  # 1 cm storage
    assert [c.name for c in frame.cameras] == [c.name for c in fresh.cameras]
    np.testing.assert_array_equal(frame.cameras[0].image, fresh.cameras[0].image)
    np.testing.assert_array_equal(scene.bev_labels[t], world.bev_label(t))
    assert len(list(source.cache.folder.glob("train-*.npz"))) == 2


def test_splits_use_disjoint_seeds(source) -> None:
    a = source.load_scene("sim-train-00000")
    b = source.load_scene("sim-val-00000")
    assert a.positions.shape != b.positions.shape or not np.allclose(a.positions, b.positions)
    with pytest.raises(DataError, match="beyond"):
        source.load_scene("sim-val-00005")
    with pytest.raises(DataError, match="bad scene name"):
        source.load_scene("scene-0001")


def test_windows_have_a_valid_now_and_full_future_near_the_ego(source, tiny_config) -> None:
    # Visibility labels (issue 13): a target's past may be partial, as on nuScenes; "now" and all
    # 60 future steps are annotated, and it moves from its first annotated step to its last.
    scene = source.load_scene("sim-train-00000")
    windows = source.windows(scene, "train")
    assert windows
    assert {w.time_index for w in windows} <= set(scene.sensors)
    assert any(w.target_index == scene.ego_index for w in windows)
    for w in windows:
        start, hi = w.time_index - PAST_STEPS + 1, w.time_index + FUTURE_STEPS
        assert scene.valid[w.target_index, w.time_index : hi + 1].all()
        lo = start + int(np.argmax(scene.valid[w.target_index, start : w.time_index + 1]))
        assert scene.agent_types[w.target_index] in (AgentType.VEHICLE, AgentType.CYCLIST)
        gap = scene.positions[w.target_index, w.time_index] - scene.positions[scene.ego_index, w.time_index]
        assert np.linalg.norm(gap) < tiny_config.bev_range_m * np.sqrt(2)
        moved = np.linalg.norm(scene.positions[w.target_index, hi] - scene.positions[w.target_index, lo])
        assert moved >= tiny_config.min_target_displacement_m


def test_decoded_frames_are_shared_by_loads_bounded_and_fresh_after_a_rewrite(
    source, monkeypatch: pytest.MonkeyPatch
) -> None:
    from bevtraj.data.sources.sim import cache

    monkeypatch.setattr(cache, "_decoded", LRUCache(cache.DECODED_FRAMES))
    reads: list[int] = []
    original = cache._LazySensors._read

    def counted(self: cache._LazySensors, t: int):  # type: ignore[no-untyped-def]
        reads.append(t)
        return original(self, t)

    monkeypatch.setattr(cache._LazySensors, "_read", counted)
    first, second = source.load_scene("sim-train-00000"), source.load_scene("sim-train-00000")
    steps = list(first.sensors)
    assert first.sensors[steps[0]] is second.sensors[steps[0]] and reads == [steps[0]]  # decoded once
    monkeypatch.setattr(cache._decoded, "capacity", 1)
    other = source.load_scene("sim-train-00001")
    other.sensors[steps[0]]
    assert len(cache._decoded) == 1  # the LRU bound holds
    first.sensors[steps[0]]
    assert reads == [steps[0], steps[0], steps[0]]  # evicted, so decoded again
    path = first.sensors.path  # type: ignore[attr-defined]
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))  # the shard was rewritten
    rewritten = source.load_scene("sim-train-00000")
    rewritten.sensors[steps[0]]
    assert len(reads) == 4  # a new file version is never served from the old decode


def test_source_options_are_what_make_source_accepts(tmp_path) -> None:
    options = source_options("sim")
    assert "progress" in options and "workers" in options and "root" not in options
    with pytest.raises(DataError, match="unknown source"):
        source_options("bogus")
    with pytest.raises(DataError, match=r"has no option 'colour'; its options: " + ", ".join(options)):
        make_source("sim", root=tmp_path, colour=1)
