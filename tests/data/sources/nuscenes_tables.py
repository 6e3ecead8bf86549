"""Write a minimal, real nuScenes table set for scene-0061 that nuscenes-devkit's ``NuScenes`` loads.

Keyframe 0 is the real mmdet3d demo keyframe (6 images, LIDAR_TOP .pcd.bin, calibration and ego
pose from its info pickle); tracks and the later ego poses come from the ScenarioNet scene-0061
pickle (its step 0 is that keyframe). One synthetic previous LiDAR sweep (the same cloud seen from
a pose 0.6 m behind, 50 ms earlier) exercises the sweep chain. Later keyframes have no sensor files.
"""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from PIL import Image
from scipy.spatial.transform import Rotation

VERSION = "v1.0-mini"
SCENE = "scene-0061"
CAMS = ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")
PREDICTION_JSON = "maps/prediction/prediction_scenes.json"
DESCRIPTION = "Parked truck, construction, intersection, turn left, following a van"
"""A scene description in nuScenes' scene.json style (its one tag: construction)."""
SWEEP_LAG_US = 50_000
SWEEP_SHIFT = np.array([-0.6, 0.1, 0.0])  # sweep ego pose in the keyframe ego frame
SWEEP_YAW = -0.02


class _Restricted(pickle.Unpickler):
    """Numpy arrays / scalars only; any other class becomes a plain dict (untrusted input)."""

    _ALLOWED: ClassVar[set[tuple[str, str]]] = {
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("_codecs", "encode"),
    }

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in self._ALLOWED:
            return super().find_class(module, name)
        return dict


def load_pickle(path: Path) -> Any:
    with path.open("rb") as f:
        return _Restricted(f).load()


def quat_wxyz(matrix: np.ndarray) -> list[float]:
    x, y, z, w = Rotation.from_matrix(np.asarray(matrix, dtype=np.float64)[:3, :3]).as_quat()
    return [float(w), float(x), float(y), float(z)]


def yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def pose_of(matrix: np.ndarray) -> np.ndarray:
    """Rigid part of a (float32) 4x4 matrix, re-orthonormalised, as float64."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_matrix(np.asarray(matrix, dtype=np.float64)[:3, :3]).as_matrix()
    out[:3, 3] = np.asarray(matrix, dtype=np.float64)[:3, 3]
    return out


def build(real: Path, root: Path, prediction: bool = True) -> dict[str, Any]:
    """Write the tables under ``root``; returns what the tests compare against."""
    demo = real / "mmdet3d_nuscenes_demo" / "demo" / "data" / "nuscenes"
    info = load_pickle(next(demo.glob("*.pkl")))["data_list"][0]
    sn_path = next((real / "scenarionet_nuscenes_mini").rglob(f"sd_nuscenes_v1.0-mini_{SCENE}.pkl"))
    sn = load_pickle(sn_path)
    tables = root / VERSION
    tables.mkdir(parents=True)
    for folder in ["samples/LIDAR_TOP", "sweeps/LIDAR_TOP", "maps/prediction"] + [
        f"samples/{c}" for c in CAMS
    ]:
        (root / folder).mkdir(parents=True, exist_ok=True)
    Image.new("L", (4, 4)).save(root / "maps" / "map0.png")

    lidar2ego = pose_of(np.array(info["lidar_points"]["lidar2ego"]))
    ego2global = pose_of(np.array(info["ego2global"]))
    t0 = round(info["timestamp"] * 1e6)
    lidar_file = info["lidar_points"]["lidar_path"]
    os.symlink(demo / lidar_file, root / "samples" / "LIDAR_TOP" / lidar_file)
    os.symlink(demo / lidar_file, root / "sweeps" / "LIDAR_TOP" / ("sweep_" + lidar_file))

    sensors = [{"token": f"s-{c}", "channel": c, "modality": "camera"} for c in CAMS]
    sensors.append({"token": "s-LIDAR_TOP", "channel": "LIDAR_TOP", "modality": "lidar"})
    calib = [
        {
            "token": "cs-LIDAR_TOP",
            "sensor_token": "s-LIDAR_TOP",
            "translation": lidar2ego[:3, 3].tolist(),
            "rotation": quat_wxyz(lidar2ego),
            "camera_intrinsic": [],
        }
    ]
    ego_poses: list[dict[str, Any]] = []
    sample_data: list[dict[str, Any]] = []

    def add_pose(token: str, m: np.ndarray, ts: int) -> str:
        ego_poses.append(
            {"token": token, "timestamp": ts, "translation": m[:3, 3].tolist(), "rotation": quat_wxyz(m)}
        )
        return token

    cam_truth = {}
    for c in CAMS:
        cam = info["images"][c]
        cam2ego = pose_of(np.array(cam["cam2ego"]))
        lidar2cam = np.array(cam["lidar2cam"], dtype=np.float64)
        # The info's lidar2cam goes lidar -> ego(lidar) -> global -> ego(camera) -> camera.
        ego_cam = pose_of(ego2global @ lidar2ego @ np.linalg.inv(lidar2cam) @ np.linalg.inv(cam2ego))
        ts = round(cam["timestamp"] * 1e6)
        calib.append(
            {
                "token": f"cs-{c}",
                "sensor_token": f"s-{c}",
                "translation": cam2ego[:3, 3].tolist(),
                "rotation": quat_wxyz(cam2ego),
                "camera_intrinsic": np.asarray(cam["cam2img"]).tolist(),
            }
        )
        os.symlink(demo / cam["img_path"], root / "samples" / c / cam["img_path"])
        sample_data.append(
            {
                "token": f"sd-{c}",
                "sample_token": "sample-0",
                "ego_pose_token": add_pose(f"ep-{c}", ego_cam, ts),
                "calibrated_sensor_token": f"cs-{c}",
                "timestamp": ts,
                "fileformat": "jpg",
                "is_key_frame": True,
                "height": 900,
                "width": 1600,
                "filename": f"samples/{c}/{cam['img_path']}",
                "prev": "",
                "next": "",
            }
        )
        cam_truth[c] = {"K": np.asarray(cam["cam2img"], float), "lidar2cam": lidar2cam}

    tracks = sn["tracks"]
    n_kf = (sn["length"] - 1) // 5 + 1
    jitter = [0, 1200, -800, 300]
    times = [t0 + 500_000 * k + jitter[k % 4] * (k > 0) for k in range(n_kf)]
    samples, ego_at = [], []
    for k in range(n_kf):
        samples.append(
            {
                "token": f"sample-{k}",
                "timestamp": times[k],
                "prev": f"sample-{k - 1}" if k else "",
                "next": f"sample-{k + 1}" if k + 1 < n_kf else "",
                "scene_token": "scene-tok",
            }
        )
        if k == 0:
            ego = ego2global
        else:
            st = tracks["ego"]["state"]
            ego = np.eye(4)
            ego[:3, :3] = Rotation.from_euler("z", st["heading"][5 * k]).as_matrix()
            ego[:3, 3] = st["position"][5 * k]
        ego_at.append(ego)
        sample_data.append(
            {
                "token": f"sd-lidar-{k}",
                "sample_token": f"sample-{k}",
                "ego_pose_token": add_pose(f"ep-lidar-{k}", ego, times[k]),
                "calibrated_sensor_token": "cs-LIDAR_TOP",
                "timestamp": times[k],
                "fileformat": "pcd",
                "is_key_frame": True,
                "height": 0,
                "width": 0,
                "filename": f"samples/LIDAR_TOP/{lidar_file}"
                if k == 0
                else f"samples/LIDAR_TOP/absent-{k}.pcd.bin",
                "prev": "sd-sweep" if k == 0 else f"sd-lidar-{k - 1}",
                "next": f"sd-lidar-{k + 1}" if k + 1 < n_kf else "",
            }
        )
    rel = np.eye(4)
    rel[:3, :3] = Rotation.from_euler("z", SWEEP_YAW).as_matrix()
    rel[:3, 3] = SWEEP_SHIFT
    sweep_ego = ego2global @ rel
    sample_data.append(
        {
            "token": "sd-sweep",
            "sample_token": "sample-0",
            "ego_pose_token": add_pose("ep-sweep", sweep_ego, t0 - SWEEP_LAG_US),
            "calibrated_sensor_token": "cs-LIDAR_TOP",
            "timestamp": t0 - SWEEP_LAG_US,
            "fileformat": "pcd",
            "is_key_frame": False,
            "height": 0,
            "width": 0,
            "filename": f"sweeps/LIDAR_TOP/sweep_{lidar_file}",
            "prev": "",
            "next": "sd-lidar-0",
        }
    )

    categories = sorted({v["metadata"]["type"] for kk, v in tracks.items() if kk != "ego"})
    cat_token = {c: f"cat-{i}" for i, c in enumerate(categories)}
    instances, anns = [], []
    for inst, tr in tracks.items():
        if inst == "ego":
            continue
        st = tr["state"]
        steps = [k for k in range(n_kf) if st["valid"][5 * k]]
        if not steps:
            continue
        toks = [f"ann-{inst}-{k}" for k in steps]
        for i, k in enumerate(steps):
            s5 = 5 * k
            anns.append(
                {
                    "token": toks[i],
                    "sample_token": f"sample-{k}",
                    "instance_token": inst,
                    "visibility_token": "4",
                    "attribute_tokens": [],
                    "translation": [float(v) for v in st["position"][s5]],
                    "size": [
                        float(st["width"][s5, 0]),
                        float(st["length"][s5, 0]),
                        float(st["height"][s5, 0]),
                    ],
                    "rotation": yaw_quat(float(st["heading"][s5])),
                    "prev": toks[i - 1] if i else "",
                    "next": toks[i + 1] if i + 1 < len(toks) else "",
                    "num_lidar_pts": 1,
                    "num_radar_pts": 0,
                }
            )
        instances.append(
            {
                "token": inst,
                "category_token": cat_token[tr["metadata"]["type"]],
                "nbr_annotations": len(toks),
                "first_annotation_token": toks[0],
                "last_annotation_token": toks[-1],
            }
        )

    # Prediction pairs: moving vehicles at keyframes 4 and 10 with 6 s of future annotations.
    pairs = []
    for inst, tr in tracks.items():
        st = tr["state"]
        if inst == "ego" or tr["type"] != "VEHICLE":
            continue
        for k in (4, 10):
            if st["valid"][5 * k : 5 * (k + 12) + 1].all():
                pairs.append(f"{inst}_sample-{k}")
    if prediction:
        (root / PREDICTION_JSON).write_text(json.dumps({SCENE: pairs}))

    write = {
        "category": [{"token": t, "name": c, "description": ""} for c, t in cat_token.items()],
        "attribute": [{"token": "attr-0", "name": "vehicle.moving", "description": ""}],
        "visibility": [{"token": "4", "level": "v80-100", "description": ""}],
        "instance": instances,
        "sensor": sensors,
        "calibrated_sensor": calib,
        "ego_pose": ego_poses,
        "log": [
            {
                "token": "log-0",
                "logfile": "n015-2018-07-24-11-22-45+0800",
                "vehicle": "n015",
                "date_captured": "2018-07-24",
                "location": "singapore-onenorth",
            }
        ],
        "scene": [
            {
                "token": "scene-tok",
                "log_token": "log-0",
                "nbr_samples": n_kf,
                "first_sample_token": "sample-0",
                "last_sample_token": f"sample-{n_kf - 1}",
                "name": SCENE,
                "description": DESCRIPTION,
            }
        ],
        "sample": samples,
        "sample_data": sample_data,
        "sample_annotation": anns,
        "map": [
            {
                "token": "map-0",
                "log_tokens": ["log-0"],
                "category": "semantic_prior",
                "filename": "maps/map0.png",
            }
        ],
    }
    for name, records in write.items():
        (tables / f"{name}.json").write_text(json.dumps(records))
    return {
        "info": info,
        "demo": demo,
        "scenarionet": sn,
        "lidar2ego": lidar2ego,
        "ego2global": ego2global,
        "sweep_ego": sweep_ego,
        "ego_at": ego_at,
        "cams": cam_truth,
        "pairs": pairs,
        "n_kf": n_kf,
    }
