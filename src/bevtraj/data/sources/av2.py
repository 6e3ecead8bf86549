"""Argoverse 2 Sensor logs -> ``Scene`` (source ``av2``), read with pyarrow (no av2 package needed).

Layout of one log folder (found recursively under ``root``)::

    <log_id>/annotations.feather            cuboids in the ego frame of each LiDAR sweep (10 Hz)
             (or annotations_with_ego.feather, which adds the ego as an EGO_VEHICLE cuboid)
    <log_id>/city_SE3_egovehicle.feather    ego -> city poses (~200 Hz); optional, see below
    <log_id>/sensors/lidar/<ts_ns>.feather  x, y, z, intensity, laser_number, offset_ns (ego frame)
    <log_id>/calibration/{intrinsics,egovehicle_SE3_sensor}.feather
    <log_id>/sensors/cameras/<camera>/<ts_ns>.jpg

Timeline: the annotation (= LiDAR sweep) timestamps, 10 Hz, all steps are real measurements.
Frames: cuboids are moved into the city frame with the ego pose at their sweep (exact timestamp match,
else the nearest pose within 50 ms). A log without poses gets its ego motion from its own cuboid
tracks (:func:`odometry_from_tracks`; the log frame is then the ego frame of the first sweep) and a
warning. The ego is a track of its own (id = the EGO_VEHICLE uuid when the file has one, else "ego";
size 4.87 x 1.85 x 1.48 m); an EGO_VEHICLE cuboid is never an ordinary agent.

Categories: VEHICLE <- REGULAR_VEHICLE, LARGE_VEHICLE, BOX_TRUCK, TRUCK, TRUCK_CAB, SCHOOL_BUS, BUS,
ARTICULATED_BUS, VEHICULAR_TRAILER, RAILED_VEHICLE (motor vehicles and what they tow move like
vehicles); PEDESTRIAN <- PEDESTRIAN, OFFICIAL_SIGNALER; CYCLIST <- BICYCLIST, MOTORCYCLIST,
WHEELED_RIDER (a rider on two wheels); everything else (parked BICYCLE / MOTORCYCLE without rider,
signs, cones, strollers, animals, ...) -> OTHER.

Splits: a log belongs to ``train`` / ``val`` / ``test`` when one of its folders below ``root`` has
that name (the AV2 release layout ``<split>/<log_id>``); logs under none of them belong to
``default_split`` (``val``: the shipped av2-api fixtures are val logs). ``all`` is every log.

Target selection (the paper's, with the authors' later fixes): see :meth:`AV2SensorSource.windows`.

Cameras: AV2 has 7 ring cameras; the nuScenes slots are filled by viewing direction
(CAM_FRONT <- ring_front_center, CAM_FRONT_LEFT/RIGHT <- ring_front_left/right, CAM_BACK_LEFT/RIGHT <-
ring_side_left/right). AV2 has no rear-centre camera, so CAM_BACK stays absent (camera_valid False);
the rear_left / rear_right cameras are not used. Images are resized to ``image_size`` with the
intrinsics scaled to match (lens distortion is ignored). Logs without images have no cameras.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bevtraj.conventions import BEV_RANGE_M, CURRENT_INDEX, FUTURE_STEPS, AgentType
from bevtraj.data.inputs import CAMERAS, LIDAR
from bevtraj.data.schema import CameraFrame, DataError, Scene, SensorFrame, Window
from bevtraj.data.sources.av2_io import (
    POSE_COLUMNS,
    city_poses_at,
    odometry_from_tracks,
    pose_matrices,
    read_feather,
    yaw_of,
)
from bevtraj.data.sources.base import Source, register_source
from bevtraj.data.sources.options import as_bool, as_choice, as_float, as_int, as_size
from bevtraj.data.targets import track_path_length
from bevtraj.typing import NDArray

log = logging.getLogger(__name__)

EGO_SIZE = (4.87, 1.85, 1.48)
"""Ego length, width, height (m), as in the authors' AV2 conversion."""
EGO_CATEGORY = "EGO_VEHICLE"

CATEGORY_TO_TYPE: dict[str, AgentType] = {
    **dict.fromkeys(
        (
            "REGULAR_VEHICLE",
            "LARGE_VEHICLE",
            "BOX_TRUCK",
            "TRUCK",
            "TRUCK_CAB",
            "SCHOOL_BUS",
            "BUS",
            "ARTICULATED_BUS",
            "VEHICULAR_TRAILER",
            "RAILED_VEHICLE",
        ),
        AgentType.VEHICLE,
    ),
    "PEDESTRIAN": AgentType.PEDESTRIAN,
    "OFFICIAL_SIGNALER": AgentType.PEDESTRIAN,
    "BICYCLIST": AgentType.CYCLIST,
    "MOTORCYCLIST": AgentType.CYCLIST,
    "WHEELED_RIDER": AgentType.CYCLIST,
}

CAMERA_MAP: dict[str, str] = {
    "CAM_FRONT": "ring_front_center",
    "CAM_FRONT_RIGHT": "ring_front_right",
    "CAM_FRONT_LEFT": "ring_front_left",
    "CAM_BACK_LEFT": "ring_side_left",
    "CAM_BACK_RIGHT": "ring_side_right",
}

ANNOTATION_FILES = ("annotations.feather", "annotations_with_ego.feather")
_ANN_COLUMNS = ("timestamp_ns", "track_uuid", "category", "length_m", "width_m", "height_m", *POSE_COLUMNS)
_SPLIT_FOLDERS = ("train", "val", "test")


@dataclass(frozen=True)
class TargetRules:
    """The AV2 target selection (paper; authors' fixed version, e35dede).

    Attributes:
        min_seen_fraction: Valid steps / log steps a track needs (over the whole log).
        min_moving_m: Path length along the valid positions a track needs (whole log; gaps are
            joined straight, as ScenarioNet's ``moving_distance``).
        max_targets: Targets kept per window, nearest to the ego first.
        stride: Steps between window "now"s (5 = 0.5 s).
        require_full_future: The target must be valid at all 60 future steps.
        first_now: The earliest "now" step (20: a full 2 s past inside the log; 0 also allows
            windows at a log's first sweep, e.g. the shipped fixture log whose only sweep is there).
    """

    min_seen_fraction: float = 0.6
    min_moving_m: float = 4.0
    max_targets: int = 5
    stride: int = 5
    require_full_future: bool = True
    first_now: int = CURRENT_INDEX

    @staticmethod
    def from_option(value: TargetRules | Mapping[str, Any] | None) -> TargetRules:
        """Rules from a ``TargetRules``, a mapping of some of its fields (``rules.stride=1``) or None."""
        if value is None or isinstance(value, TargetRules):
            return value or TargetRules()
        owner = "av2"
        if not isinstance(value, Mapping):
            raise DataError(f"{owner} option rules={value!r}: must be a mapping of TargetRules fields")
        known = [f.name for f in fields(TargetRules)]
        unknown = sorted(set(value) - set(known))
        if unknown:
            raise DataError(f"{owner} option rules has no field {unknown}; its fields: {', '.join(known)}")
        rules = TargetRules()
        checks: dict[str, Any] = {
            "min_seen_fraction": lambda v: as_float(owner, "rules.min_seen_fraction", v, 0.0, 1.0),
            "min_moving_m": lambda v: as_float(owner, "rules.min_moving_m", v, 0.0),
            "max_targets": lambda v: as_int(owner, "rules.max_targets", v, 1),
            "stride": lambda v: as_int(owner, "rules.stride", v, 1),
            "require_full_future": lambda v: as_bool(owner, "rules.require_full_future", v),
            "first_now": lambda v: as_int(owner, "rules.first_now", v, 0),
        }
        return replace(rules, **{k: checks[k](v) for k, v in value.items()})


def find_logs(root: Path) -> dict[str, Path]:
    """Log id -> log folder for every folder under ``root`` with an annotation file."""
    if not root.is_dir():
        raise DataError(f"{root}: AV2 root folder not found")
    found: dict[str, Path] = {}
    for name in ANNOTATION_FILES:
        for ann in root.rglob(name):
            folder = ann.parent
            if folder.name in found and found[folder.name] != folder:
                raise DataError(f"{folder}: log id {folder.name} appears twice (also {found[folder.name]})")
            found[folder.name] = folder
    return dict(sorted(found.items()))


@register_source
class AV2SensorSource(Source):
    """Argoverse 2 Sensor dataset adapter.

    Args:
        root: Folder searched recursively for log folders.
        sweeps: Previous LiDAR sweeps aggregated with the current one (those whose files exist).
        default_split: Split of logs that sit under no ``train`` / ``val`` / ``test`` folder.
        image_size: (H, W) every camera image is resized to.
        rules: Target selection rules (or a mapping of some of their fields, e.g. from
            ``--source-option rules.first_now=0``).
    """

    name: ClassVar[str] = "av2"
    splits: ClassVar[tuple[str, ...]] = ("train", "val", "test", "all")
    all_agents: ClassVar[bool] = True
    bev_extent_m: float | None = BEV_RANGE_M

    def __init__(
        self,
        root: str | Path,
        sweeps: int = 9,
        default_split: str = "val",
        image_size: tuple[int, int] = (900, 1600),
        rules: TargetRules | Mapping[str, Any] | None = None,
    ) -> None:
        self.root = Path(root)
        self.sweeps = as_int(self.name, "sweeps", sweeps, 0)
        self.default_split = as_choice(self.name, "default_split", default_split, _SPLIT_FOLDERS)
        self.image_size = as_size(self.name, "image_size", image_size)
        self.rules = TargetRules.from_option(rules)
        self._logs = find_logs(self.root)
        if not self._logs:
            raise DataError(f"{self.root}: no AV2 log folders (with {' or '.join(ANNOTATION_FILES)}) found")

    def split_of(self, log_id: str) -> str:
        """The folder-derived split of one log."""
        parts = self._logs[log_id].relative_to(self.root).parts[:-1]
        named = [p for p in parts if p in _SPLIT_FOLDERS]
        return named[-1] if named else self.default_split

    def scene_names(self, split: str) -> list[str]:
        self.check_split(split)
        return [n for n in self._logs if split == "all" or self.split_of(n) == split]

    def log_dir(self, name: str) -> Path:
        if name not in self._logs:
            raise DataError(f"AV2 log {name!r} not found under {self.root}")
        return self._logs[name]

    def load_scene(self, name: str) -> Scene:
        folder = self.log_dir(name)
        ann_path = next(folder / f for f in ANNOTATION_FILES if (folder / f).is_file())
        cols = read_feather(ann_path, _ANN_COLUMNS, finite=("length_m", "width_m", "height_m", *POSE_COLUMNS))
        if len(cols["timestamp_ns"]) == 0:
            raise DataError(f"{ann_path}: no cuboids")
        ts_ns = np.unique(cols["timestamp_ns"].astype(np.int64))
        if len(ts_ns) > 1 and np.median(np.diff(ts_ns)) > 0.2e9:
            raise DataError(
                f"{ann_path}: sweeps are {np.median(np.diff(ts_ns)) * 1e-9:.2f} s apart, not 10 Hz"
            )
        row_t = np.searchsorted(ts_ns, cols["timestamp_ns"])
        is_ego = cols["category"] == EGO_CATEGORY
        ego_ids = sorted(set(cols["track_uuid"][is_ego].tolist()))
        if len(ego_ids) > 1:
            raise DataError(f"{ann_path}: {len(ego_ids)} EGO_VEHICLE tracks")
        ego_id = ego_ids[0] if ego_ids else "ego"

        box = pose_matrices(cols)  # object -> ego of its sweep
        pose_path = folder / "city_SE3_egovehicle.feather"
        if pose_path.is_file():
            city_ego = city_poses_at(pose_path, ts_ns)
        else:
            keep = ~is_ego
            city_ego = odometry_from_tracks(
                ts_ns, cols["track_uuid"][keep], row_t[keep], box[keep, :3, 3], str(ann_path)
            )
            log.warning(
                "%s: no city_SE3_egovehicle.feather; ego motion estimated from the cuboid tracks", folder
            )
        city_box = city_ego[row_t] @ box

        agents = cols["track_uuid"][~is_ego]
        ids = sorted(set(agents.tolist()))
        if ego_id in ids:
            raise DataError(f"{ann_path}: track id {ego_id!r} clashes with the ego id")
        a, t = len(ids) + 1, len(ts_ns)
        row = {k: i for i, k in enumerate(ids)}
        agent_row = np.array([row[k] for k in agents], dtype=np.int64)
        sel = np.flatnonzero(~is_ego)
        positions = np.zeros((a, t, 2))
        headings = np.zeros((a, t))
        valid = np.zeros((a, t), dtype=bool)
        positions[agent_row, row_t[sel]] = city_box[sel, :2, 3]
        headings[agent_row, row_t[sel]] = yaw_of(city_box[sel, :3, :3])
        if len(set(zip(agent_row.tolist(), row_t[sel].tolist(), strict=True))) != len(sel):
            raise DataError(f"{ann_path}: a track has two cuboids at one timestamp")
        valid[agent_row, row_t[sel]] = True
        ego = a - 1
        positions[ego] = city_ego[:, :2, 3]
        headings[ego] = yaw_of(city_ego[:, :3, :3])
        valid[ego] = True

        sizes = np.zeros((a, 3))
        types = np.full(a, int(AgentType.OTHER), dtype=np.int64)
        dims = np.stack([cols["length_m"], cols["width_m"], cols["height_m"]], axis=1)[sel]
        cats = cols["category"][sel]
        order = np.argsort(agent_row, kind="stable")
        bounds = np.searchsorted(agent_row[order], np.arange(a))
        for i in range(a - 1):
            rows = order[bounds[i] : bounds[i + 1]]
            sizes[i] = np.median(dims[rows], axis=0)
            values, counts = np.unique(cats[rows], return_counts=True)
            types[i] = int(CATEGORY_TO_TYPE.get(str(values[np.argmax(counts)]), AgentType.OTHER))
        sizes[ego] = EGO_SIZE
        types[ego] = int(AgentType.VEHICLE)

        return Scene(
            name=name,
            source=self.name,
            timestamps=ts_ns.astype(np.float64) * 1e-9,
            agent_ids=(*ids, ego_id),
            agent_types=types,
            sizes=sizes,
            positions=positions,
            headings=headings,
            valid=valid,
            ego_index=ego,
            keyframe=np.ones(t, dtype=bool),
            sensors=_LidarFrames(self, folder, ts_ns, city_ego),
        )

    def windows(self, scene: Scene, split: str) -> list[Window]:
        """Targets: vehicles (not the ego) seen for >= 60 % of the log that move >= 4 m over it.

        "Now" runs over steps 20, 25, ... (a full 2 s past inside the log; ``rules.first_now`` and
        ``rules.stride``) up to T - 61 (a full 6 s future inside the log). At each "now", a
        qualifying vehicle must be valid there (and, with ``require_full_future``, at all 60
        future steps); the ``max_targets`` with the smallest mean
        distance to the ego (per-step ego position, over the target's valid steps of the 81-step
        window) are kept, each as its own window.
        """
        self.check_split(split)
        return select_av2_targets(scene, self.rules)


def select_av2_targets(scene: Scene, rules: TargetRules) -> list[Window]:
    """The AV2 target selection of :meth:`AV2SensorSource.windows` on any scene."""
    valid = np.asarray(scene.valid, dtype=bool)
    a, t = valid.shape
    seen = valid.sum(axis=1) / t
    moving = track_path_length(scene, np.arange(a), join_gaps=True)
    qualifies = (
        (np.asarray(scene.agent_types) == int(AgentType.VEHICLE))
        & (np.arange(a) != scene.ego_index)
        & (seen >= rules.min_seen_fraction)
        & (moving >= rules.min_moving_m)
    )
    ego_pos = scene.positions[scene.ego_index]
    dist = np.linalg.norm(scene.positions - ego_pos[None], axis=-1)  # (A, T), per-step ego position
    out: list[Window] = []
    for now in range(rules.first_now, t - FUTURE_STEPS, rules.stride):
        span = slice(max(now - CURRENT_INDEX, 0), now + FUTURE_STEPS + 1)
        ok = qualifies & valid[:, now] & valid[scene.ego_index, now]
        if rules.require_full_future:
            ok &= valid[:, now + 1 : now + FUTURE_STEPS + 1].all(axis=1)
        rows = np.flatnonzero(ok)
        if len(rows) == 0:
            continue
        both = valid[rows, span] & valid[scene.ego_index, span][None]
        mean = np.where(both, dist[rows, span], 0.0).sum(axis=1) / np.maximum(both.sum(axis=1), 1)
        for i in np.lexsort((rows, mean))[: rules.max_targets]:
            out.append(Window(scene.name, now, int(rows[i])))
    return out


class _LidarFrames(Mapping[int, SensorFrame]):
    """Lazy ``Scene.sensors``: step -> aggregated sweeps (+ cameras), only steps with a LiDAR file."""

    def __init__(self, source: AV2SensorSource, folder: Path, ts_ns: NDArray, city_ego: NDArray) -> None:
        self._source, self._folder, self._ts, self._poses = source, folder, ts_ns, city_ego
        lidar = folder / "sensors" / "lidar"
        self._steps = [i for i, ts in enumerate(ts_ns) if (lidar / f"{int(ts)}.feather").is_file()]
        self._has_cameras: bool | None = None

    def __len__(self) -> int:
        return len(self._steps)

    def __iter__(self) -> Iterator[int]:
        return iter(self._steps)

    def __contains__(self, step: object) -> bool:
        return step in self._steps

    def inputs_at(self, step: int) -> frozenset[str]:
        """The sensor inputs of ``step`` without reading them (see :mod:`bevtraj.data.inputs`)."""
        if step not in self._steps:
            return frozenset()
        if self._has_cameras is None:
            self._has_cameras = any(self._camera_images(name) for name in CAMERA_MAP.values())
        return frozenset((LIDAR, CAMERAS) if self._has_cameras else (LIDAR,))

    def _camera_images(self, av2_name: str) -> list[Path]:
        folder = self._folder / "sensors" / "cameras" / av2_name
        return sorted(folder.glob("*.jpg")) if folder.is_dir() else []

    def __getitem__(self, step: int) -> SensorFrame:
        if step not in self._steps:
            raise KeyError(step)
        now = self._steps.index(step)
        chosen = self._steps[max(0, now - self._source.sweeps) : now + 1]
        now_inv = np.linalg.inv(self._poses[step])
        clouds = []
        for s in reversed(chosen):  # current sweep first
            pts = read_sweep(self._folder / "sensors" / "lidar" / f"{int(self._ts[s])}.feather")
            rel = now_inv @ self._poses[s]
            xyz = pts[:, :3].astype(np.float64) @ rel[:3, :3].T + rel[:3, 3]
            lag = np.full((len(pts), 1), (self._ts[step] - self._ts[s]) * 1e-9)
            clouds.append(np.concatenate([xyz, pts[:, 3:4], lag], axis=1).astype(np.float32))
        return SensorFrame(lidar=np.concatenate(clouds), cameras=self._cameras(step))

    def _cameras(self, step: int) -> tuple[CameraFrame, ...]:
        cam_root = self._folder / "sensors" / "cameras"
        if not cam_root.is_dir():
            return ()
        calib = self._folder / "calibration"
        intr = read_feather(
            calib / "intrinsics.feather",
            ("sensor_name", "fx_px", "fy_px", "cx_px", "cy_px", "height_px", "width_px"),
            finite=("fx_px", "fy_px", "cx_px", "cy_px"),
        )
        extr = read_feather(
            calib / "egovehicle_SE3_sensor.feather", ("sensor_name", *POSE_COLUMNS), POSE_COLUMNS
        )
        ego_sensor = dict(zip(extr["sensor_name"].tolist(), pose_matrices(extr), strict=True))
        intr_row = {n: i for i, n in enumerate(intr["sensor_name"].tolist())}
        frames = []
        for name, av2_name in CAMERA_MAP.items():
            images = self._camera_images(av2_name)
            if not images or av2_name not in intr_row or av2_name not in ego_sensor:
                continue
            stamps = np.array([int(p.stem) for p in images], dtype=np.int64)
            pick = int(np.argmin(np.abs(stamps - self._ts[step])))
            i = intr_row[av2_name]
            k = np.array(
                [
                    [intr["fx_px"][i], 0.0, intr["cx_px"][i]],
                    [0.0, intr["fy_px"][i], intr["cy_px"][i]],
                    [0, 0, 1],
                ],
                dtype=np.float64,
            )
            image, k = load_image(images[pick], k, self._source.image_size)
            # Camera pose at its own exposure time moved into the ego frame of this sweep is not
            # available without image poses; the rig extrinsics are used (<= 50 ms apart).
            frames.append(CameraFrame(name=name, image=image, intrinsics=k, cam_to_ego=ego_sensor[av2_name]))
        return tuple(frames)


def read_sweep(path: Path) -> NDArray:
    """One AV2 LiDAR sweep -> (P, 4) float32 x, y, z (ego frame), intensity."""
    cols = read_feather(path, ("x", "y", "z", "intensity"), finite=("x", "y", "z"))
    return np.stack([cols[c].astype(np.float32) for c in ("x", "y", "z", "intensity")], axis=1)


def load_image(path: Path, intrinsics: NDArray, size: tuple[int, int]) -> tuple[NDArray, NDArray]:
    """Read an RGB image resized to ``size`` (H, W); returns it with the matching (3, 3) intrinsics."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            rgb = img.convert("RGB")
            w0, h0 = rgb.size
            rgb = rgb.resize((size[1], size[0]), Image.Resampling.BILINEAR)
    except (OSError, UnidentifiedImageError) as err:
        raise DataError(f"{path}: unreadable image ({err})") from None
    k = intrinsics.copy()
    k[0] *= size[1] / w0
    k[1] *= size[0] / h0
    return np.asarray(rgb, dtype=np.uint8), k
