"""nuScenes adapter end to end through nuscenes-devkit's ``NuScenes`` on a table set written here
around the real demo keyframe (t = 0 of scene-0061) and the ScenarioNet tracks of that scene."""

from __future__ import annotations

import json
import logging
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bevtraj.conventions import CAMERA_NAMES, AgentType
from bevtraj.data.schema import DataError, Scene
from bevtraj.data.sources.base import make_source

sys.path.insert(0, str(Path(__file__).parent))
import nuscenes_tables as tables

pytest.importorskip("nuscenes")
from bevtraj.data.sources.nuscenes import NuScenesSource


@pytest.fixture(scope="module")
def built(real_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    root = tmp_path_factory.mktemp("nuscenes")
    return root, tables.build(real_data, root)


@pytest.fixture(scope="module")
def source(built: tuple[Path, dict[str, Any]]) -> NuScenesSource:
    return NuScenesSource(built[0], version=tables.VERSION, sweeps=9)


@pytest.fixture(scope="module")
def scene(source: NuScenesSource) -> Scene:
    return source.load_scene(tables.SCENE)


def _points_in_box(points: np.ndarray, centre: np.ndarray, lwh: np.ndarray, yaw: float) -> int:
    c, s = np.cos(yaw), np.sin(yaw)
    d = points[:, :3] - centre
    lx, ly = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    inside = (np.abs(lx) <= lwh[0] / 2) & (np.abs(ly) <= lwh[1] / 2) & (np.abs(d[:, 2]) <= lwh[2] / 2)
    return int(inside.sum())


def _points_in_oriented_box(points: np.ndarray, box_to_frame: np.ndarray, lwh: np.ndarray) -> int:
    local = (points[:, :3] - box_to_frame[:3, 3]) @ box_to_frame[:3, :3]
    return int((np.abs(local) <= lwh / 2).all(axis=1).sum())


def test_splits_and_challenge_windows(source: NuScenesSource, scene: Scene, built: tuple[Path, Any]) -> None:
    truth = built[1]
    assert source.challenge
    assert source.scene_names("mini_train") == [tables.SCENE]
    assert source.scene_names("mini_val") == []
    with pytest.raises(DataError, match="no split 'bogus'"):
        source.scene_names("bogus")
    with pytest.raises(DataError, match=r"does not belong to version v1\.0-mini"):
        source.scene_names("train")
    windows = source.windows(scene, "mini_train")
    got = sorted(f"{scene.agent_ids[w.target_index]}_sample-{w.time_index // 5}" for w in windows)
    assert got == sorted(truth["pairs"]) and len(got) >= 10
    assert all(scene.keyframe[w.time_index] for w in windows)


def test_tracks_match_scenarionet(scene: Scene, built: tuple[Path, Any]) -> None:
    sn = built[1]["scenarionet"]["tracks"]
    assert scene.num_steps == 191 and np.array_equal(np.flatnonzero(scene.keyframe), np.arange(0, 191, 5))
    assert (np.diff(scene.timestamps) > 0).all()
    np.testing.assert_allclose(np.diff(scene.timestamps).mean(), 0.1, atol=1e-3)
    row = {k: i for i, k in enumerate(scene.agent_ids)}
    sn_types = {
        "VEHICLE": AgentType.VEHICLE,
        "PEDESTRIAN": AgentType.PEDESTRIAN,
        "CYCLIST": AgentType.CYCLIST,
    }
    checked = 0
    for inst, tr in sn.items():
        if inst == "ego":
            continue
        st = tr["state"]
        kv = st["valid"][::5].astype(bool)
        if not kv.any():
            continue
        i = row[inst]
        assert np.array_equal(scene.valid[i, ::5], kv)
        np.testing.assert_allclose(scene.positions[i, ::5][kv], st["position"][::5, :2][kv], atol=1e-9)
        dyaw = np.angle(np.exp(1j * (scene.headings[i, ::5][kv] - st["heading"][::5][kv])))
        assert np.abs(dyaw).max() < 1e-9
        # Between keyframes ScenarioNet interpolated linearly as well.
        both = scene.valid[i] & st["valid"].astype(bool)
        np.testing.assert_allclose(scene.positions[i][both], st["position"][both, :2], atol=0.02)
        lwh = np.stack([st["length"][::5, 0], st["width"][::5, 0], st["height"][::5, 0]], axis=1)[kv]
        np.testing.assert_allclose(scene.sizes[i], np.median(lwh, axis=0))
        assert scene.agent_types[i] == sn_types.get(tr["type"], AgentType.OTHER)
        checked += 1
    assert checked == scene.num_agents - 1 == 225
    ego = scene.ego_index
    assert scene.agent_ids[ego] == "ego" and scene.valid[ego].all()
    np.testing.assert_allclose(scene.sizes[ego], [4.084, 1.73, 1.562])  # length > width: not swapped
    ego_at = built[1]["ego_at"]
    np.testing.assert_allclose(scene.positions[ego, ::5], [m[:2, 3] for m in ego_at], atol=1e-9)
    np.testing.assert_allclose(
        scene.positions[ego, 5:][::5], sn["ego"]["state"]["position"][5::5, :2], atol=1e-9
    )


def test_cameras(source: NuScenesSource, scene: Scene, built: tuple[Path, Any]) -> None:
    assert list(scene.sensors) == [0]
    frame = scene.sensors[0]
    assert tuple(c.name for c in frame.cameras) == CAMERA_NAMES
    lidar2ego = built[1]["lidar2ego"]
    for cam in frame.cameras:
        truth = built[1]["cams"][cam.name]
        assert cam.image.shape == (900, 1600, 3) and cam.image.std() > 10
        np.testing.assert_allclose(cam.intrinsics, truth["K"], rtol=1e-12)
        # camera -> ego(now) composed with lidar -> ego(now) must give the info's lidar -> camera.
        np.testing.assert_allclose(np.linalg.inv(cam.cam_to_ego) @ lidar2ego, truth["lidar2cam"], atol=2e-4)
    small = NuScenesSource(built[0], sweeps=0, image_scale=0.25).load_scene(tables.SCENE).sensors[0]
    for cam in small.cameras:
        assert cam.image.shape == (225, 400, 3)
        k = built[1]["cams"][cam.name]["K"]
        np.testing.assert_allclose(cam.intrinsics[:2], k[:2] * 0.25, rtol=1e-12)
    assert NuScenesSource(built[0], cameras=False).load_scene(tables.SCENE).sensors[0].cameras == ()


def test_lidar_in_ego_frame_and_sweeps(scene: Scene, built: tuple[Path, Any]) -> None:
    truth = built[1]
    info = truth["info"]
    raw = np.fromfile(truth["demo"] / info["lidar_points"]["lidar_path"], dtype=np.float32).reshape(-1, 5)
    frame = scene.sensors[0]
    pts = frame.lidar
    assert pts.dtype == np.float32 and pts.shape == (2 * len(raw), 5)
    key, sweep = pts[pts[:, 4] == 0], pts[pts[:, 4] > 0]
    l2e = np.array(info["lidar_points"]["lidar2ego"], dtype=np.float64)
    np.testing.assert_allclose(key[:, :3], raw[:, :3] @ l2e[:3, :3].T + l2e[:3, 3], atol=1e-4)
    np.testing.assert_array_equal(key[:, 3], raw[:, 3])
    np.testing.assert_allclose(sweep[:, 4], tables.SWEEP_LAG_US * 1e-6, rtol=1e-6)
    # The sweep is the same cloud seen from a pose SWEEP_SHIFT / SWEEP_YAW away in the keyframe frame.
    rot = Rotation.from_euler("z", tables.SWEEP_YAW).as_matrix()
    expect = (raw[:, :3] @ l2e[:3, :3].T + l2e[:3, 3]) @ rot.T + tables.SWEEP_SHIFT
    np.testing.assert_allclose(sweep[:, :3], expect, atol=1e-3)
    only_key = NuScenesSource(built[0], sweeps=0).load_scene(tables.SCENE).sensors[0].lidar
    np.testing.assert_array_equal(only_key, key)


def test_lidar_points_fill_annotated_boxes(scene: Scene, built: tuple[Path, Any]) -> None:
    info = built[1]["info"]
    key = scene.sensors[0].lidar
    key = key[key[:, 4] == 0].astype(np.float64)
    l2e = np.array(info["lidar_points"]["lidar2ego"], dtype=np.float64)
    # mmdet3d boxes (LiDAR frame, bottom centre): counted on the raw sweep in the LiDAR frame and
    # on our points with the box moved into the ego frame by the info's lidar2ego, the counts agree.
    raw = np.fromfile(built[1]["demo"] / info["lidar_points"]["lidar_path"], dtype=np.float32)
    raw = raw.reshape(-1, 5).astype(np.float64)
    checked = 0
    for inst in info["instances"]:
        x, y, z, dx, dy, dz, yaw = inst["bbox_3d"]
        if inst["num_lidar_pts"] < 20:
            continue
        box = np.eye(4)
        box[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
        box[:3, 3] = [x, y, z + dz / 2]
        in_lidar = _points_in_oriented_box(raw, box, np.array([dx, dy, dz]))
        in_ego = _points_in_oriented_box(key, l2e @ box, np.array([dx, dy, dz]))
        assert in_lidar > 0 and abs(in_ego - in_lidar) <= 1, (in_ego, in_lidar)
        checked += 1
    assert checked >= 5
    # Scene tracks (world frame) put into the ego frame at step 0 land on LiDAR returns.
    ego = scene.ego_index
    c, s = np.cos(scene.headings[ego, 0]), np.sin(scene.headings[ego, 0])
    near = 0
    for i in np.flatnonzero((scene.agent_types == AgentType.VEHICLE) & scene.valid[:, 0]):
        if i == ego:
            continue
        d = scene.positions[i, 0] - scene.positions[ego, 0]
        local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        if np.hypot(*local) > 50:
            continue
        yaw = scene.headings[i, 0] - scene.headings[ego, 0]
        lwh = scene.sizes[i] + [0.0, 0.0, 10.0]  # any height: ground z is not in the Scene
        assert _points_in_box(key, np.array([*local, 0.0]), lwh, yaw) > 0
        near += 1
    assert near >= 3


def test_fallback_scene_split(
    built: tuple[Path, Any], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    root = tmp_path / "plain"
    root.mkdir()
    for name in (tables.VERSION, "samples", "sweeps"):
        os.symlink(built[0] / name, root / name)
    (root / "maps").mkdir()
    os.symlink(built[0] / "maps" / "map0.png", root / "maps" / "map0.png")
    src = make_source("nuscenes", root=root, version=tables.VERSION)
    assert isinstance(src, NuScenesSource) and not src.challenge
    with caplog.at_level(logging.WARNING):
        assert src.scene_names("mini_train") == [tables.SCENE]
    assert "prediction-challenge" in caplog.text
    scene = src.load_scene(tables.SCENE)
    windows = src.windows(scene, "mini_train")
    assert windows and all(scene.keyframe[w.time_index] for w in windows)
    assert all(scene.agent_types[w.target_index] == AgentType.VEHICLE for w in windows)
    assert all(w.time_index + 60 < scene.num_steps for w in windows)


def _copy_root(built: tuple[Path, Any], dst: Path) -> Path:
    dst.mkdir()
    (dst / tables.VERSION).mkdir()
    for f in (built[0] / tables.VERSION).iterdir():
        (dst / tables.VERSION / f.name).write_bytes(f.read_bytes())
    for name in ("samples", "sweeps", "maps"):
        os.symlink(built[0] / name, dst / name)
    return dst


def test_bad_input(built: tuple[Path, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(DataError, match="table folder not found"):
        NuScenesSource(tmp_path / "nope")
    root = _copy_root(built, tmp_path / "bad")
    sample = root / tables.VERSION / "sample.json"
    sample.write_text(sample.read_text()[:-100])
    with pytest.raises(DataError, match=r"sample\.json: not valid JSON") as err:
        NuScenesSource(root)
    assert "\n" not in str(err.value)
    pred = tmp_path / "pred"
    pred.mkdir()
    for name in (tables.VERSION, "samples", "sweeps"):
        os.symlink(built[0] / name, pred / name)
    (pred / "maps" / "prediction").mkdir(parents=True)
    os.symlink(built[0] / "maps" / "map0.png", pred / "maps" / "map0.png")
    (pred / tables.PREDICTION_JSON).write_text('{"scene-0061": ["a_b", ')
    with pytest.raises(DataError, match=r"prediction_scenes\.json: not valid JSON"):
        NuScenesSource(pred).scene_names("mini_train")
    monkeypatch.setitem(sys.modules, "nuscenes.nuscenes", None)
    with pytest.raises(DataError, match=r"pip install bevtraj\[nuscenes\]"):
        NuScenesSource(built[0])


def test_nan_pose_and_truncated_lidar(built: tuple[Path, Any], tmp_path: Path) -> None:
    root = _copy_root(built, tmp_path / "nan")
    poses = root / tables.VERSION / "ego_pose.json"
    records = json.loads(poses.read_text())
    next(r for r in records if r["token"] == "ep-lidar-3")["translation"][0] = float("nan")
    poses.write_text(json.dumps(records))  # Python's json writes NaN, as a broken exporter might
    src = NuScenesSource(root)
    with pytest.raises(DataError, match=r"ego_pose\.json: translation must be 3 finite numbers"):
        src.load_scene(tables.SCENE)
    with pytest.raises(DataError, match="not in"):
        src.load_scene("scene-9999")

    trunc = tmp_path / "trunc"
    trunc.mkdir()
    for name in (tables.VERSION, "sweeps", "maps"):
        os.symlink(built[0] / name, trunc / name)
    for sub in (built[0] / "samples").iterdir():
        (trunc / "samples" / sub.name).mkdir(parents=True)
        for f in sub.iterdir():
            os.symlink(f.resolve(), trunc / "samples" / sub.name / f.name)
    lidar = next((trunc / "samples" / "LIDAR_TOP").iterdir())
    data = lidar.read_bytes()
    lidar.unlink()
    lidar.write_bytes(data[:-8])
    scene = NuScenesSource(trunc, sweeps=0).load_scene(tables.SCENE)
    with pytest.raises(DataError, match="not a whole number of 5-float points"):
        _ = scene.sensors[0]


def test_tags_from_the_description_and_the_ego_as_a_target(source: NuScenesSource, scene: Scene) -> None:
    from bevtraj.baselines import ConstantVelocity
    from bevtraj.data.dataset import WindowDataset
    from bevtraj.eval.evaluate import evaluate

    assert scene.tags == {"construction"}
    assert source.all_agents and source.bev_extent_m is not None and source.bev_extent_m >= 50.0
    plain = WindowDataset(source, "mini_train", sensors=False)
    with_ego = WindowDataset(source, "mini_train", sensors=False, ego_targets=True)
    extra = with_ego.windows[len(plain.windows) :]
    assert with_ego.windows[: len(plain.windows)] == plain.windows
    frames = {w.time_index for w in plain.windows if w.time_index + 60 < scene.num_steps}
    assert extra and {w.target_index for w in extra} == {scene.ego_index}
    assert {w.time_index for w in extra} == frames  # the ego is valid at every step
    result = evaluate(ConstantVelocity(), source, "mini_train", progress=False, ego_targets=True)
    slices = result["slices"]
    assert slices["ego"]["num_scored"] == len(extra)
    assert slices["others"]["num_scored"] + len(extra) == result["num_scored"]
    assert slices["construction"]["num_scored"] == result["num_scored"]
    assert set(slices["ego"]["protocols"]) == {"paper", "nuscenes", "av2"}
