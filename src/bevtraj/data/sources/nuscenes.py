"""nuScenes -> ``Scene`` (source ``nuscenes``) through nuscenes-devkit's ``NuScenes`` tables.

Timeline: a scene's 2 Hz keyframes (samples), upsampled x5 to 10 Hz by
:func:`bevtraj.data.resample.interpolate_keyframes`; ``Scene.keyframe`` marks the real keyframes
(every 5th step). Tracks: one row per annotated instance (world frame; annotation ``size`` is
[width, length, height] and becomes length, width, height), plus the ego from the ego pose of each
keyframe's LIDAR_TOP sample_data (id ``ego``, size 4.084 x 1.73 x 1.562 m: length, width, height).
Categories: ``vehicle.bicycle`` / ``vehicle.motorcycle`` -> CYCLIST, other ``vehicle.*`` -> VEHICLE,
``human.pedestrian.*`` -> PEDESTRIAN, everything else -> OTHER.

Splits: with ``maps/prediction/prediction_scenes.json`` under the data root, the prediction-challenge
split (``mini_train``, ``mini_val``, ``train``, ``train_val``, ``val``) and its (instance, sample)
pairs are the windows. Without it, the devkit's scene splits are used instead (``train`` = the
train scenes after the first 200, ``train_val`` = those 200, as the challenge defines them) with
the default target selection (vehicles at keyframes with a full 6 s future), and a warning says so.

Sensors (``Scene.sensors[step]`` at every keyframe whose LIDAR_TOP file exists, loaded lazily):
the six cameras with intrinsics (scaled with the image by ``image_scale``) and camera -> ego
extrinsics (camera -> ego at the camera's time -> global -> ego at the LIDAR_TOP keyframe), and the
LIDAR_TOP keyframe plus up to ``sweeps`` previous sweeps, each moved into the keyframe's ego frame
through its own ego pose, as float32 (P, 5) x, y, z, intensity, time lag (s).

Tags: from the scene description (:func:`bevtraj.data.tags.description_tags`), as the paper slices
the validation set (rain, night, construction, heavy_traffic).

Vector map (``Scene.vector_map``, built only when asked for): the devkit's map expansion of the
scene's location (:mod:`bevtraj.data.sources.nuscenes_map`); without it, a clear error.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from bevtraj.conventions import BEV_RANGE_M, CAMERA_NAMES, KEYFRAME_STRIDE, AgentType
from bevtraj.data import inputs
from bevtraj.data.resample import interpolate_keyframes
from bevtraj.data.schema import CameraFrame, DataError, Scene, SensorFrame, Window
from bevtraj.data.sources.av2_io import quat_to_matrix
from bevtraj.data.sources.base import Source, register_source
from bevtraj.data.sources.nuscenes_map import nuscenes_scene_map
from bevtraj.data.sources.options import as_bool, as_choice, as_float, as_int
from bevtraj.data.tags import description_tags
from bevtraj.data.vector_map import LazySceneMap
from bevtraj.typing import NDArray

log = logging.getLogger(__name__)

EGO_SIZE = (4.084, 1.73, 1.562)
"""nuScenes ego (Renault Zoe) length, width, height in metres (the authors' release swapped l/w)."""
EGO_ID = "ego"
LIDAR = "LIDAR_TOP"
PREDICTION_SCENES = Path("maps") / "prediction" / "prediction_scenes.json"
VERSIONS: tuple[str, ...] = ("v1.0-mini", "v1.0-trainval")
_MINI_SPLITS = ("mini_train", "mini_val")
_ANNOTATION_FIELDS = ("instance_token", "translation", "rotation", "size", "category_name")
_NUM_IN_TRAIN_VAL = 200  # the devkit's prediction split: train_val = the first 200 train scenes


def category_type(category: str) -> AgentType:
    """nuScenes category name -> :class:`AgentType`."""
    if category in ("vehicle.bicycle", "vehicle.motorcycle"):
        return AgentType.CYCLIST
    if category.startswith("vehicle."):
        return AgentType.VEHICLE
    if category.startswith("human.pedestrian."):
        return AgentType.PEDESTRIAN
    return AgentType.OTHER


def pose_matrix(translation: Any, rotation: Any, where: str) -> NDArray:
    """nuScenes translation (3,) + quaternion (w, x, y, z) -> (4, 4); DataError on bad values."""
    t = np.asarray(translation, dtype=np.float64)
    q = np.asarray(rotation, dtype=np.float64)
    if t.shape != (3,) or q.shape != (4,) or not (np.isfinite(t).all() and np.isfinite(q).all()):
        raise DataError(f"{where}: translation must be 3 finite numbers and rotation a finite quaternion")
    try:
        r = quat_to_matrix(*(q[i : i + 1] for i in range(4)))[0]
    except DataError:
        raise DataError(f"{where}: zero-norm rotation quaternion") from None
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = r, t
    return out


@register_source
class NuScenesSource(Source):
    """nuScenes adapter (needs ``pip install bevtraj[nuscenes]``).

    Args:
        root: nuScenes data root (holds ``<version>/*.json``, ``samples/``, ``sweeps/``, ``maps/``).
        version: ``v1.0-mini`` or ``v1.0-trainval``.
        sweeps: Previous LiDAR sweeps aggregated with each keyframe.
        image_scale: Camera images are resized by this factor (intrinsics scaled to match).
        cameras: Whether sensor frames include the camera images.
        verbose: Let the devkit print its loading messages.
    """

    name: ClassVar[str] = "nuscenes"
    splits: ClassVar[tuple[str, ...]] = ("mini_train", "mini_val", "train", "train_val", "val")
    all_agents: ClassVar[bool] = True
    bev_extent_m: float | None = BEV_RANGE_M

    def __init__(
        self,
        root: str | Path,
        version: str = "v1.0-mini",
        sweeps: int = 9,
        image_scale: float = 1.0,
        cameras: bool = True,
        verbose: bool = False,
    ) -> None:
        self.root, self.version = Path(root), as_choice(self.name, "version", version, VERSIONS)
        self.sweeps = as_int(self.name, "sweeps", sweeps, 0)
        self.image_scale = as_float(self.name, "image_scale", image_scale, 0.01, 4.0)
        self.cameras = as_bool(self.name, "cameras", cameras)
        self.nusc = _open_devkit(self.root, version, as_bool(self.name, "verbose", verbose))
        self._scenes = {s["name"]: s for s in self.nusc.scene}
        self.challenge = (self.root / PREDICTION_SCENES).is_file()
        self._pairs: dict[str, dict[str, list[tuple[str, str]]]] = {}
        self._warned = False

    def check_split(self, split: str) -> None:
        super().check_split(split)
        if (split in _MINI_SPLITS) != (self.version == "v1.0-mini"):
            raise DataError(f"nuScenes split {split!r} does not belong to version {self.version}")

    def scene_names(self, split: str) -> list[str]:
        self.check_split(split)
        if self.challenge:
            return sorted(self._challenge_pairs(split))
        if not self._warned:
            log.warning(
                "%s not found: using the nuScenes scene splits and default targets, "
                "not the prediction-challenge split",
                self.root / PREDICTION_SCENES,
            )
            self._warned = True
        from nuscenes.utils.splits import create_splits_scenes

        scenes = create_splits_scenes()["train" if split == "train_val" else split]
        if split == "train":
            scenes = scenes[_NUM_IN_TRAIN_VAL:]
        elif split == "train_val":
            scenes = scenes[:_NUM_IN_TRAIN_VAL]
        return sorted(s for s in scenes if s in self._scenes)

    def _challenge_pairs(self, split: str) -> dict[str, list[tuple[str, str]]]:
        """Scene name -> (instance, sample) tokens of the prediction-challenge split."""
        if split not in self._pairs:
            from nuscenes.eval.prediction.splits import get_prediction_challenge_split

            path = self.root / PREDICTION_SCENES
            try:
                tokens = get_prediction_challenge_split(split, dataroot=str(self.root))
            except (json.JSONDecodeError, UnicodeDecodeError) as err:
                raise DataError(f"{path}: not valid JSON ({err})") from None
            except (AttributeError, TypeError) as err:
                raise DataError(f"{path}: expected {{scene: [instance_sample, ...]}} ({err})") from None
            by_scene: dict[str, list[tuple[str, str]]] = {}
            sample_tokens = self.nusc._token2ind["sample"]
            for token in tokens:
                inst, _, sample = str(token).partition("_")
                if sample not in sample_tokens:
                    continue  # a scene of the split that this copy of the dataset lacks
                scene = self.nusc.get("scene", self.nusc.get("sample", sample)["scene_token"])["name"]
                by_scene.setdefault(scene, []).append((inst, sample))
            self._pairs[split] = by_scene
        return self._pairs[split]

    def load_scene(self, name: str) -> Scene:
        if name not in self._scenes:
            raise DataError(f"nuScenes scene {name!r} not in {self.root / self.version}")
        try:
            return self._load_scene(name)
        except KeyError as err:
            raise DataError(
                f"{self.root / self.version}: scene {name!r}: a table record lacks the field {err}, "
                "or refers to a token no table has"
            ) from None

    def _load_scene(self, name: str) -> Scene:
        nusc = self.nusc
        samples = []
        token = self._scenes[name]["first_sample_token"]
        while token:
            samples.append(nusc.get("sample", token))
            token = samples[-1]["next"]
        k = len(samples)
        times = np.array([s["timestamp"] for s in samples], dtype=np.float64) * 1e-6
        table = self.root / self.version

        ids = sorted({nusc.get("sample_annotation", a)["instance_token"] for s in samples for a in s["anns"]})
        row = {tok: i for i, tok in enumerate(ids)}
        a = len(ids) + 1
        pos, yaw = np.zeros((a, k, 2)), np.zeros((a, k))
        size, valid = np.zeros((a, k, 3)), np.zeros((a, k), dtype=bool)
        types = np.full(a, int(AgentType.OTHER), dtype=np.int64)
        for j, s in enumerate(samples):
            for ann_token in s["anns"]:
                ann = nusc.get("sample_annotation", ann_token)
                where = f"{table}/sample_annotation.json {ann_token}"
                lacking = [key for key in _ANNOTATION_FIELDS if key not in ann]
                if lacking:
                    raise DataError(f"{where}: the record has no {', '.join(map(repr, lacking))} field")
                i = row[ann["instance_token"]]
                m = pose_matrix(ann["translation"], ann["rotation"], where)
                wlh = np.asarray(ann["size"], dtype=np.float64)
                if wlh.shape != (3,) or not np.isfinite(wlh).all() or (wlh < 0).any():
                    raise DataError(f"{where}: bad size {ann['size']}")
                pos[i, j], yaw[i, j] = m[:2, 3], np.arctan2(m[1, 0], m[0, 0])
                size[i, j] = wlh[[1, 0, 2]]
                valid[i, j] = True
                types[i] = int(category_type(ann["category_name"]))
            ego = self._ego_pose(s)
            pos[-1, j], yaw[-1, j] = ego[:2, 3], np.arctan2(ego[1, 0], ego[0, 0])
        valid[-1] = True
        size[-1] = EGO_SIZE
        types[-1] = int(AgentType.VEHICLE)

        dense = interpolate_keyframes(times, pos, yaw, valid, factor=KEYFRAME_STRIDE)
        sizes = np.array([np.median(size[i][valid[i]], axis=0) for i in range(a)])
        keyframe_steps = {j * KEYFRAME_STRIDE: s for j, s in enumerate(samples)}
        log_token = self._scenes[name].get("log_token")
        location = nusc.get("log", log_token).get("location") if log_token else None
        return Scene(
            name=name,
            source=self.name,
            timestamps=dense.times,
            agent_ids=(*ids, EGO_ID),
            agent_types=types,
            sizes=sizes,
            positions=dense.positions,
            headings=dense.headings,
            valid=dense.valid,
            ego_index=a - 1,
            keyframe=dense.keyframe,
            sensors=_SensorFrames(self, keyframe_steps),
            tags=description_tags(self._scenes[name].get("description", "")),
            vector_map=None
            if location is None
            else LazySceneMap(nuscenes_scene_map, self.root, str(location)),
        )

    def windows(self, scene: Scene, split: str) -> list[Window]:
        """The challenge split's (instance, sample) pairs of ``scene``; else the default selection."""
        self.check_split(split)
        if not self.challenge:
            from bevtraj.data.targets import select_windows

            return select_windows(scene, keyframes_only=True, require_full_future=True)
        row = {tok: i for i, tok in enumerate(scene.agent_ids)}
        step_of: dict[str, int] = {}
        token = self._scenes[scene.name]["first_sample_token"]
        while token:
            step_of[token] = len(step_of) * KEYFRAME_STRIDE
            token = self.nusc.get("sample", token)["next"]
        out = []
        for inst, sample in self._challenge_pairs(split).get(scene.name, []):
            if inst not in row or sample not in step_of:
                raise DataError(f"{self.root / PREDICTION_SCENES}: {inst}_{sample} is not in {scene.name}")
            out.append(Window(scene.name, step_of[sample], row[inst]))
        return sorted(out, key=lambda w: (w.time_index, w.target_index))

    # -- poses and sensors -------------------------------------------------------------------------

    def _ego_pose(self, sample: dict[str, Any]) -> NDArray:
        if LIDAR not in sample["data"]:
            raise DataError(
                f"{self.root / self.version}/sample_data.json: sample {sample['token']} has no {LIDAR}"
            )
        return self._sd_ego(self.nusc.get("sample_data", sample["data"][LIDAR]))

    def _sd_ego(self, sd: dict[str, Any]) -> NDArray:
        """Ego -> global (4, 4) at one sample_data record."""
        pose = self.nusc.get("ego_pose", sd["ego_pose_token"])
        return pose_matrix(pose["translation"], pose["rotation"], f"{self.root / self.version}/ego_pose.json")

    def _sd_sensor(self, sd: dict[str, Any]) -> tuple[NDArray, dict[str, Any]]:
        """Sensor -> ego (4, 4) of one sample_data record, and its calibrated_sensor record."""
        cs = self.nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        where = f"{self.root / self.version}/calibrated_sensor.json {cs['token']}"
        return pose_matrix(cs["translation"], cs["rotation"], where), cs

    def sensor_frame(self, sample: dict[str, Any]) -> SensorFrame:
        """LiDAR (keyframe + sweeps) and cameras of one sample, in its LIDAR_TOP ego frame."""
        sd = self.nusc.get("sample_data", sample["data"][LIDAR])
        global_to_now = np.linalg.inv(self._sd_ego(sd))
        t_now = sd["timestamp"]
        clouds, missing = [], 0
        for i in range(self.sweeps + 1):
            path = self.root / sd["filename"]
            if i > 0 and not path.is_file():
                missing += 1
            else:
                pts = read_lidar_bin(path)
                m = global_to_now @ self._sd_ego(sd) @ self._sd_sensor(sd)[0]
                xyz = pts[:, :3].astype(np.float64) @ m[:3, :3].T + m[:3, 3]
                lag = np.full((len(pts), 1), (t_now - sd["timestamp"]) * 1e-6)
                clouds.append(np.concatenate([xyz, pts[:, 3:4], lag], axis=1).astype(np.float32))
            if not sd["prev"]:
                break
            sd = self.nusc.get("sample_data", sd["prev"])
        if missing:
            log.warning("sample %s: %d LiDAR sweep file(s) missing, skipped", sample["token"], missing)
        cams: tuple[CameraFrame, ...] = ()
        if self.cameras:
            cams = tuple(self._camera(sample, n, global_to_now) for n in CAMERA_NAMES if n in sample["data"])
        return SensorFrame(lidar=np.concatenate(clouds), cameras=cams)

    def _camera(self, sample: dict[str, Any], name: str, global_to_now: NDArray) -> CameraFrame:
        sd = self.nusc.get("sample_data", sample["data"][name])
        sensor_to_ego, cs = self._sd_sensor(sd)
        k = np.asarray(cs["camera_intrinsic"], dtype=np.float64)
        if k.shape != (3, 3) or not np.isfinite(k).all():
            raise DataError(
                f"{self.root / self.version}/calibrated_sensor.json {cs['token']}: bad camera_intrinsic"
            )
        cam_to_ego = global_to_now @ self._sd_ego(sd) @ sensor_to_ego
        image, k = load_scaled_image(self.root / sd["filename"], k, self.image_scale)
        return CameraFrame(name=name, image=image, intrinsics=k, cam_to_ego=cam_to_ego)


class _SensorFrames(Mapping[int, SensorFrame]):
    """Lazy ``Scene.sensors``: keyframe step -> sensor frame, for keyframes whose LiDAR file exists."""

    def __init__(self, source: NuScenesSource, samples: dict[int, dict[str, Any]]) -> None:
        self._source = source
        nusc = source.nusc
        self._samples = {
            step: s
            for step, s in samples.items()
            if (source.root / nusc.get("sample_data", s["data"][LIDAR])["filename"]).is_file()
        }

    def __len__(self) -> int:
        return len(self._samples)

    def __iter__(self) -> Iterator[int]:
        return iter(self._samples)

    def __contains__(self, step: object) -> bool:
        return step in self._samples

    def inputs_at(self, step: int) -> frozenset[str]:
        """The sensor inputs of ``step`` without reading them (see :mod:`bevtraj.data.inputs`)."""
        sample = self._samples.get(step)
        if sample is None:
            return frozenset()
        cameras = self._source.cameras and any(name in sample["data"] for name in CAMERA_NAMES)
        return frozenset((inputs.LIDAR, inputs.CAMERAS) if cameras else (inputs.LIDAR,))

    def __getitem__(self, step: int) -> SensorFrame:
        return self._source.sensor_frame(self._samples[step])


def read_lidar_bin(path: Path) -> NDArray:
    """A nuScenes ``.pcd.bin`` -> (P, 5) float32 x, y, z, intensity, ring (sensor frame)."""
    if not path.is_file():
        raise DataError(f"{path}: LiDAR file not found")
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size % 5:
        raise DataError(f"{path}: {path.stat().st_size} bytes is not a whole number of 5-float points")
    pts = raw.reshape(-1, 5)
    if not np.isfinite(pts[:, :4]).all():
        raise DataError(f"{path}: NaN or inf in the points")
    return pts


def load_scaled_image(path: Path, intrinsics: NDArray, scale: float) -> tuple[NDArray, NDArray]:
    """Read an RGB image, resized by ``scale``; returns (H, W, 3) uint8 and the matching intrinsics."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            rgb = img.convert("RGB")
    except (OSError, UnidentifiedImageError) as err:
        raise DataError(f"{path}: unreadable image ({type(err).__name__})") from None
    k = intrinsics.copy()
    if scale != 1.0:
        w0, h0 = rgb.size
        w, h = max(1, round(w0 * scale)), max(1, round(h0 * scale))
        rgb = rgb.resize((w, h), Image.Resampling.BILINEAR)
        k[0] *= w / w0
        k[1] *= h / h0
    return np.asarray(rgb, dtype=np.uint8), k


def _open_devkit(root: Path, version: str, verbose: bool) -> Any:
    """``NuScenes(version, root)`` with one-line errors for a missing devkit, folder or bad table."""
    try:
        from nuscenes.nuscenes import NuScenes
    except ImportError:
        raise DataError("the nuscenes source needs nuscenes-devkit: pip install bevtraj[nuscenes]") from None
    tables = root / version
    if not tables.is_dir():
        raise DataError(f"{tables}: nuScenes table folder not found")
    try:
        return NuScenes(version=version, dataroot=str(root), verbose=verbose)
    except Exception as err:  # the devkit raises anything (asserts, KeyError...): name the table
        raise DataError(_explain_devkit_failure(tables, err)) from None


def _explain_devkit_failure(tables: Path, err: Exception) -> str:
    """Find which table broke the devkit's loader (only runs on the error path)."""
    names = "category attribute visibility instance sensor calibrated_sensor ego_pose log scene sample"
    names += " sample_data sample_annotation map"
    for name in names.split():
        path = tables / f"{name}.json"
        if not path.is_file():
            return f"{path}: table not found"
        try:
            with path.open() as f:
                records = json.load(f)
        except (json.JSONDecodeError, UnicodeDecodeError) as bad:
            return f"{path}: not valid JSON ({bad})"
        if not isinstance(records, list) or not all(isinstance(r, dict) and "token" in r for r in records):
            return f"{path}: expected a list of records with a 'token'"
    return f"{tables}: the nuScenes devkit could not index the tables ({type(err).__name__}: {err})"
