"""On-disk scene cache: compressed ``.npz`` shards of a few scenes each, one folder per config.

Layout: ``<root>/<config fingerprint>/<split>-<shard:05d>.npz`` holding the scenes
``shard * shard_size ... + shard_size - 1`` of that split, every array keyed ``s<i>/<field>``;
``config.json`` beside them records the generator config. LiDAR is stored as 1 cm integers
(x, y, z int16; intensity uint8; sweep index uint8), so a cached sample is small.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Final

import numpy as np

from bevtraj.conventions import DT
from bevtraj.data.inputs import CAMERAS, LIDAR
from bevtraj.data.schema import CameraFrame, DataError, Scene, SensorFrame
from bevtraj.data.vector_map import LazySceneMap, lanes_map
from bevtraj.lru import LRUCache
from bevtraj.sim.config import WorldConfig


def encode_scene(scene: Scene, index: int) -> dict[str, np.ndarray]:
    """Arrays of one scene for a shard (keys prefixed ``s<index>/``)."""
    p = f"s{index}/"
    out: dict[str, np.ndarray] = {
        p + "name": np.array(scene.name),
        p + "agent_ids": np.array(scene.agent_ids),
        p + "agent_types": scene.agent_types.astype(np.int8),
        p + "sizes": scene.sizes.astype(np.float32),
        p + "positions": scene.positions.astype(np.float64),
        p + "headings": scene.headings.astype(np.float64),
        p + "valid": scene.valid,
        p + "keyframe": np.asarray(scene.keyframe, dtype=bool),
        p + "ego_index": np.array(scene.ego_index),
        p + "num_steps": np.array(scene.num_steps),
        p + "tags": np.array(sorted(scene.tags), dtype="U16"),
        p + "lane_len": np.array([len(ln) for ln in scene.lanes], dtype=np.int32),
        p + "lane_xy": np.concatenate(scene.lanes).astype(np.float32) if scene.lanes else np.zeros((0, 2)),
    }
    steps = sorted(scene.bev_labels)
    out[p + "bev_steps"] = np.array(steps, dtype=np.int32)
    if steps:
        out[p + "bev"] = np.stack([scene.bev_labels[t] for t in steps]).astype(np.uint8)
    sensor_steps = sorted(scene.sensors)
    out[p + "sensor_steps"] = np.array(sensor_steps, dtype=np.int32)
    for t in sensor_steps:
        frame = scene.sensors[t]
        pts = frame.lidar
        out[p + f"lidar_xyz/{t}"] = np.round(pts[:, :3] * 100).astype(np.int16)
        out[p + f"lidar_int/{t}"] = np.clip(np.round(pts[:, 3]), 0, 255).astype(np.uint8)
        out[p + f"lidar_lag/{t}"] = np.round(pts[:, 4] / DT).astype(np.uint8)
        if frame.cameras:
            out[p + f"images/{t}"] = np.stack([c.image for c in frame.cameras])
            if p + "intrinsics" not in out:
                out[p + "camera_names"] = np.array([c.name for c in frame.cameras])
                out[p + "intrinsics"] = np.stack([c.intrinsics for c in frame.cameras]).astype(np.float32)
                out[p + "cam_to_ego"] = np.stack([c.cam_to_ego for c in frame.cameras]).astype(np.float32)
    return out


DECODED_FRAMES: Final = 2048
"""Decoded sensor frames kept per process (LRU; about 270 kB each at the demo preset)."""

_decoded: LRUCache[tuple[str, int, str, int], SensorFrame] = LRUCache(DECODED_FRAMES)


class _LazySensors(Mapping[int, SensorFrame]):
    """Sensor frames read from a shard on first access, then kept in a per-process LRU.

    Several windows share a sensor frame, and pre-training, training and scoring read the same
    frames, so decoding each frame once per process (not once per window or per dataset) is what
    makes loading fast. Frames are keyed by shard path, its modification time, scene and step, so a
    regenerated shard is read again. Pickling (DataLoader workers) carries only the path and keys.
    """

    def __init__(self, path: Path, prefix: str, steps: tuple[int, ...], cams: dict[str, np.ndarray] | None):
        self.path, self.prefix, self.steps, self.cams = path, prefix, steps, cams
        self._key = (str(path), path.stat().st_mtime_ns, prefix)

    def __contains__(self, t: object) -> bool:
        return t in self.steps

    def inputs_at(self, t: int) -> frozenset[str]:
        """The sensor inputs of step ``t`` without decoding it (see :mod:`bevtraj.data.inputs`)."""
        if t not in self.steps:
            return frozenset()
        return frozenset((LIDAR, CAMERAS) if self.cams is not None else (LIDAR,))

    def __getitem__(self, t: int) -> SensorFrame:
        key = (*self._key, t)
        frame = _decoded.get(key)
        if frame is None:
            frame = self._read(t)
            _decoded.put(key, frame)
        return frame

    def _read(self, t: int) -> SensorFrame:
        if t not in self.steps:
            raise KeyError(t)
        p = self.prefix
        with np.load(self.path) as z:
            xyz = z[p + f"lidar_xyz/{t}"].astype(np.float32) / 100.0
            inten = z[p + f"lidar_int/{t}"].astype(np.float32)
            lag = z[p + f"lidar_lag/{t}"].astype(np.float32) * np.float32(DT)
            lidar = np.column_stack((xyz, inten, lag)).astype(np.float32)
            cams: tuple[CameraFrame, ...] = ()
            if self.cams is not None:
                images = z[p + f"images/{t}"]
                cams = tuple(
                    CameraFrame(str(n), images[k], self.cams["intrinsics"][k], self.cams["cam_to_ego"][k])
                    for k, n in enumerate(self.cams["names"])
                )
        return SensorFrame(lidar, cams)

    def __iter__(self) -> Iterator[int]:
        return iter(self.steps)

    def __len__(self) -> int:
        return len(self.steps)


def decode_scene(path: Path, z: Any, index: int) -> Scene:
    """Rebuild scene ``index`` of an open shard ``z`` (sensors stay on disk until accessed)."""
    p = f"s{index}/"
    try:
        n = int(z[p + "num_steps"])
        lane_len = z[p + "lane_len"]
        lane_xy = z[p + "lane_xy"].astype(np.float64)
        cuts = np.cumsum(lane_len)[:-1]
        lanes = tuple(np.split(lane_xy, cuts)) if len(lane_len) else ()
        bev_steps = [int(t) for t in z[p + "bev_steps"]]
        bev = z[p + "bev"] if bev_steps else np.zeros((0,))
        cams = None
        if p + "intrinsics" in z.files:
            cams = {
                "names": z[p + "camera_names"],
                "intrinsics": z[p + "intrinsics"],
                "cam_to_ego": z[p + "cam_to_ego"],
            }
        steps = tuple(int(t) for t in z[p + "sensor_steps"])
        return Scene(
            name=str(z[p + "name"]),
            source="sim",
            timestamps=np.arange(n, dtype=np.float64) * DT,
            agent_ids=tuple(str(a) for a in z[p + "agent_ids"]),
            agent_types=z[p + "agent_types"].astype(np.int64),
            sizes=z[p + "sizes"].astype(np.float64),
            positions=z[p + "positions"],
            headings=z[p + "headings"],
            valid=z[p + "valid"],
            ego_index=int(z[p + "ego_index"]),
            keyframe=z[p + "keyframe"].astype(bool),
            sensors=_LazySensors(path, p, steps, cams),
            bev_labels={t: bev[k] for k, t in enumerate(bev_steps)},
            lanes=lanes,
            tags=frozenset(str(t) for t in z[p + "tags"]),
            vector_map=LazySceneMap(lanes_map, lanes, f"sim cache {path} scene s{index}"),
        )
    except KeyError as err:
        raise DataError(f"sim cache {path}: scene s{index} is incomplete ({err})") from err


class SceneCache:
    """The shard files of one config under ``root`` (see module docstring)."""

    def __init__(self, root: Path, config: WorldConfig, shard_size: int = 4) -> None:
        if shard_size < 1:
            raise ValueError(f"sim cache: shard_size must be >= 1, got {shard_size}")
        self.folder = Path(root) / config.fingerprint()
        self.shard_size = shard_size
        self.config = config

    def shard_path(self, split: str, shard: int) -> Path:
        return self.folder / f"{split}-{shard:05d}.npz"

    def shard_of(self, index: int) -> tuple[int, int]:
        return index // self.shard_size, index % self.shard_size

    def has(self, split: str, shard: int) -> bool:
        return self.shard_path(split, shard).is_file()

    def write(self, split: str, shard: int, arrays: dict[str, np.ndarray]) -> Path:
        """Write one shard atomically (temporary file, then rename)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        meta = self.folder / "config.json"
        if not meta.exists():
            tmp_meta = meta.with_suffix(f".tmp{os.getpid()}")
            tmp_meta.write_text(json.dumps(self.config.to_dict(), indent=1, default=str))
            os.replace(tmp_meta, meta)
        path = self.shard_path(split, shard)
        tmp = path.with_name(path.name + f".tmp{os.getpid()}.npz")
        np.savez_compressed(tmp, **arrays)  # type: ignore[arg-type]
        os.replace(tmp, path)
        return path

    def read(self, split: str, index: int) -> Scene:
        shard, k = self.shard_of(index)
        path = self.shard_path(split, shard)
        try:
            with np.load(path) as z:
                return decode_scene(path, z, k)
        except (zipfile.BadZipFile, OSError, ValueError) as err:
            if isinstance(err, DataError):
                raise
            raise DataError(f"sim cache {path}: unreadable shard ({err}); delete it to regenerate") from err
