"""ScenarioNet source: the real nuScenes-mini pickles, and hand-written bad inputs."""

from __future__ import annotations

import os
import pickle
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from bevtraj.conventions import FUTURE_STEPS, NUSCENES_EVAL_STEPS, AgentType
from bevtraj.data.dataset import WindowDataset
from bevtraj.data.safe_pickle import load_pickle
from bevtraj.data.schema import DataError
from bevtraj.data.sources.base import make_source
from bevtraj.data.sources.scenarionet import ScenarioNetSource
from bevtraj.data.windows import make_sample

MINI_VAL = {"scene-0103", "scene-0916"}


@pytest.fixture(scope="module")
def source(scenarionet_root: Path) -> ScenarioNetSource:
    src = make_source("scenarionet", scenarionet_root)
    assert isinstance(src, ScenarioNetSource)
    return src


def test_real_scenes_and_splits(source: ScenarioNetSource) -> None:
    names = source.scene_names("all")
    assert len(names) == 10 and len(set(names)) == 10
    assert set(source.scene_names("mini_val")) == MINI_VAL
    train = source.scene_names("mini_train")
    assert len(train) == 8 and set(train) == set(names) - MINI_VAL
    with pytest.raises(DataError, match="no split 'bogus'"):
        source.scene_names("bogus")


def test_real_keyframe_phase_from_the_data(source: ScenarioNetSource) -> None:
    for name in source.scene_names("all"):
        raw = load_pickle(source.scene_file(name))
        scene = source.load_scene(name)
        # Linear interpolation between keyframes: the second difference vanishes inside a segment.
        # (The ego is not interpolated: its poses are real 10 Hz measurements.)
        energy = np.zeros(5)
        for track_id, track in raw["tracks"].items():
            if track_id == raw["metadata"]["sdc_id"]:
                continue
            p = track["state"]["position"][:, :2]
            v = track["state"]["valid"] > 0
            ok = v[2:] & v[1:-1] & v[:-2]
            second = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=1)
            idx = np.arange(1, len(p) - 1)
            for phase in range(5):
                energy[phase] += second[ok & (idx % 5 == phase)].sum()
            # Every track starts and ends on a real keyframe.
            first, last = np.flatnonzero(v)[[0, -1]]
            assert scene.keyframe[first] and scene.keyframe[last]
        phase = int(np.argmax(energy))
        assert phase == 0 and energy[0] > 0.1 and energy[1:].max() < 1e-6, (name, energy)
        assert np.array_equal(np.flatnonzero(scene.keyframe), np.arange(0, scene.num_steps, 5))


def test_real_world_positions_types_and_ego(source: ScenarioNetSource) -> None:
    raw = load_pickle(source.scene_file("scene-0103"))
    scene = source.load_scene("scene-0103")
    assert scene.num_steps == raw["length"] == 196 and scene.num_agents == len(raw["tracks"])
    for row, track_id in enumerate(scene.agent_ids):
        state = raw["tracks"][track_id]["state"]
        valid = state["valid"] > 0
        assert np.array_equal(scene.valid[row], valid)
        assert np.array_equal(scene.positions[row][valid], state["position"][valid, :2])
        assert np.allclose(scene.headings[row][valid], state["heading"][valid])
    expected = Counter(
        {"VEHICLE": "VEHICLE", "PEDESTRIAN": "PEDESTRIAN", "CYCLIST": "CYCLIST"}.get(t["type"], "OTHER")
        for t in raw["tracks"].values()
    )
    got = Counter(AgentType(int(c)).name for c in scene.agent_types)
    assert got == expected and got["OTHER"] == 8  # the traffic cones
    assert scene.agent_ids[scene.ego_index] == raw["metadata"]["sdc_id"] == "ego"
    length, width, _ = scene.sizes[scene.ego_index]
    assert length > width  # the converter's swapped ego box is put right
    # One world frame: annotated agents stay within nuScenes' annotation range of the ego.
    ego_pos = scene.positions[scene.ego_index]
    for t in range(0, scene.num_steps, 5):
        others = scene.valid[:, t].copy()
        others[scene.ego_index] = False
        d = np.linalg.norm(scene.positions[others, t] - ego_pos[t], axis=1)
        assert np.median(d) < 60.0 and d.max() < 120.0


def test_real_windows_are_keyframe_vehicles_with_full_future(source: ScenarioNetSource) -> None:
    scene = source.load_scene("scene-0916")
    windows = source.windows(scene, "mini_val")
    assert len(windows) > 100
    for w in windows:
        assert scene.keyframe[w.time_index] and scene.agent_types[w.target_index] == AgentType.VEHICLE
        assert w.target_index != scene.ego_index
        assert scene.valid[w.target_index, w.time_index : w.time_index + FUTURE_STEPS + 1].all()
    sample = make_sample(scene, windows[len(windows) // 2])
    assert sample.future_keyframe[list(NUSCENES_EVAL_STEPS)].all() and sample.future_keyframe.sum() == 12
    assert sample.agent_ids[sample.ego_slot] == "ego"
    row, t = windows[len(windows) // 2].target_index, windows[len(windows) // 2].time_index
    assert np.allclose(sample.target_world, [*scene.positions[row, t], scene.headings[row, t]])


# ------------------------------------------------------------------------------------ bad input


def scenario(name: str, length: int = 100, **tracks: dict) -> dict:
    t = np.arange(length) * 0.1
    base = {
        "ego": track(np.stack((5 * t, 0 * t, 0 * t), -1)),
        "car": track(np.stack((10 + 3 * t, 2 + 0 * t, 0 * t), -1)),
    }
    base.update(tracks)
    return {
        "id": name,
        "length": length,
        "metadata": {"dataset": "nuscenes", "sample_rate": 0.1, "ts": t, "sdc_id": "ego", "id": name},
        "tracks": base,
    }


def track(position: np.ndarray, kind: str = "VEHICLE", valid: np.ndarray | None = None) -> dict:
    n = len(position)
    return {
        "type": kind,
        "state": {
            "position": position,
            "heading": np.zeros(n),
            "valid": np.ones(n) if valid is None else valid.astype(float),
            "length": np.full((n, 1), 4.5),
            "width": np.full((n, 1), 1.9),
            "height": np.full((n, 1), 1.6),
        },
        "metadata": {},
    }


def write(path: Path, data: object) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps(data))
    return path


def test_missing_or_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        ScenarioNetSource(tmp_path / "nope")
    with pytest.raises(DataError, match=r"no scenario pickles"):
        ScenarioNetSource(tmp_path)


def test_corrupt_and_malicious_files_are_skipped_and_named(tmp_path: Path) -> None:
    write(tmp_path / "a" / "sd_good.pkl", scenario("scene-good"))
    good_bytes = pickle.dumps(scenario("scene-cut"))
    (tmp_path / "a" / "sd_cut.pkl").write_bytes(good_bytes[: len(good_bytes) // 3])

    class Evil:
        def __reduce__(self):  # type: ignore[no-untyped-def]
            return (os.system, ("echo pwned",))

    write(tmp_path / "b" / "deep" / "sd_evil.pkl", {"id": "scene-evil", "tracks": Evil()})
    source = ScenarioNetSource(tmp_path)
    assert source.scene_names("all") == ["scene-good", "sd_cut", "sd_evil"]
    with pytest.warns(UserWarning, match=r"skipped 2 of 3 scenes.*sd_cut\.pkl.*(posix|os)\.system"):
        ds = WindowDataset(source, "all")
    assert len(ds) > 0 and {w.scene for w in ds.windows} == {"scene-good"}
    with pytest.raises(DataError, match=r"sd_cut\.pkl: truncated or corrupt"):
        source.load_scene("sd_cut")


def test_nan_points_single_point_and_empty_tracks(tmp_path: Path) -> None:
    n = 100
    nan_pos = np.stack((np.arange(n) * 0.3, np.ones(n), np.zeros(n)), -1)
    nan_pos[[10, 11, 50]] = np.nan
    single = np.zeros(n)
    single[35] = 1
    data = scenario(
        "scene-x",
        nan_car=track(nan_pos),
        single=track(np.ones((n, 3)), "PEDESTRIAN", valid=single),
        empty=track(np.full((n, 3), np.nan), "TRAFFIC_CONE"),
        short=track(np.ones((1, 3))),
    )
    path = write(tmp_path / "sd_x.pkl", data)
    source = ScenarioNetSource(tmp_path)
    with pytest.warns(UserWarning) as record:
        scene = source.load_scene("scene-x")
    message = str(record[0].message)
    assert str(path) in message and "3 NaN/inf points masked" in message
    assert "1 tracks without a valid point dropped" in message and "1 malformed tracks dropped" in message
    assert set(scene.agent_ids) == {"ego", "car", "nan_car", "single"}
    row = scene.agent_ids.index("nan_car")
    assert scene.valid[row].sum() == n - 3 and not scene.valid[row, [10, 11, 50]].any()
    assert np.isfinite(scene.positions).all()
    single_row = scene.agent_ids.index("single")
    assert scene.valid[single_row].sum() == 1
    sample = make_sample(scene, source.windows(scene, "all")[0])  # now = 0
    assert "nan_car" in sample.agent_ids
    late = make_sample(scene, next(w for w in source.windows(scene, "all") if w.time_index == 35))
    slot = late.agent_ids.index("single")
    assert late.agents_past_valid[slot].sum() == 1 and not late.agents_past[slot, -1, 7:9].any()


def test_short_scene_has_no_windows_and_bad_scenarios_are_errors(tmp_path: Path) -> None:
    write(tmp_path / "sd_short.pkl", scenario("scene-short", length=40))
    no_ego = scenario("scene-noego")
    no_ego["metadata"]["sdc_id"] = "nobody"
    write(tmp_path / "sd_noego.pkl", no_ego)
    write(tmp_path / "sd_list.pkl", [1, 2, 3])
    slow = scenario("scene-slow")
    slow["metadata"]["sample_rate"] = 0.5
    write(tmp_path / "sd_slow.pkl", slow)
    source = ScenarioNetSource(tmp_path)
    short = source.load_scene("scene-short")
    assert short.num_steps == 40 and source.windows(short, "all") == []
    with pytest.raises(DataError, match=r"sd_noego\.pkl: ego track sdc_id='nobody' is missing"):
        source.load_scene("scene-noego")
    with pytest.raises(DataError, match=r"sd_list\.pkl: not a ScenarioNet scenario"):
        source.load_scene("sd_list")
    with pytest.raises(DataError, match=r"sd_slow\.pkl: sample_rate 0\.5"):
        source.load_scene("scene-slow")
    with pytest.raises(DataError, match="no scene 'scene-none'"):
        source.load_scene("scene-none")
    with pytest.warns(UserWarning, match="skipped 3 of 4"):
        assert len(WindowDataset(source, "all")) == 0


def test_tags_from_metadata_where_present(tmp_path: Path, source: ScenarioNetSource) -> None:
    tagged = scenario("scene-tagged")
    tagged["metadata"]["description"] = "Night, parked cars, peds crossing"
    tagged["metadata"]["tags"] = ["rain", "fog"]  # unknown names are dropped
    write(tmp_path / "sd_tagged.pkl", tagged)
    write(tmp_path / "sd_plain.pkl", scenario("scene-plain"))
    local = ScenarioNetSource(tmp_path)
    assert local.load_scene("scene-tagged").tags == {"night", "rain"}
    assert local.load_scene("scene-plain").tags == frozenset()
    # The real nuScenes-mini conversions carry no description: no tags, no guessing.
    assert all(source.load_scene(n).tags == frozenset() for n in source.scene_names("mini_val"))
