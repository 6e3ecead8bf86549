"""ScenarioNet scenario pickles (trajectory-only): e.g. the nuScenes-mini scenes in shared data.

A ScenarioNet dataset is a folder tree of ``sd_*.pkl`` scenario files, usually with
``dataset_summary.pkl`` (file name -> metadata) and ``dataset_mapping.pkl`` (file name -> sub-folder).
Every pickle is untrusted input and is read with :mod:`bevtraj.data.safe_pickle`. A scenario is a dict:
``id``, ``length``, ``metadata`` (``dataset``, ``sample_rate``, ``ts``, ``sdc_id``, ...) and
``tracks``: id -> {``type``, ``state``: {``position`` (T, 3), ``heading`` (T,), ``valid`` (T,),
``length`` / ``width`` / ``height`` (T, 1), ...}, ``metadata``}, in the world frame.

nuScenes scenarios are 2 Hz keyframes that ScenarioNet interpolated linearly to 10 Hz starting at
the first keyframe: steps 0, 5, 10, ... are real (every track starts and ends on one of them), so
``Scene.keyframe`` marks those (the ego track is not interpolated: its poses are real at every step).
The ego is the ``sdc_id`` track. This converter's ego box has length
and width swapped (1.73 x 4.08 m); it is swapped back. Velocities are not read: windows recompute
them by backward differences. Tags come from the metadata where it has them
(:func:`bevtraj.data.tags.metadata_tags`). Trajectory-only: no BEV extent (no occupancy protocol).
The scenario's ``map_features`` become ``Scene.vector_map``, parsed only when a map is asked for
(:mod:`bevtraj.data.sources.scenarionet_map`).
"""

from __future__ import annotations

import os
import warnings
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from bevtraj.conventions import DT, KEYFRAME_STRIDE, PAST_STEPS, AgentType
from bevtraj.data.safe_pickle import load_pickle
from bevtraj.data.schema import DataError, Scene, Window
from bevtraj.data.sources.base import Source, register_source
from bevtraj.data.sources.options import as_agent_types, as_bool, as_float, as_int
from bevtraj.data.sources.scenarionet_map import parse_map_features
from bevtraj.data.tags import metadata_tags
from bevtraj.data.targets import select_windows
from bevtraj.data.vector_map import LazySceneMap
from bevtraj.typing import NDArray

NUSCENES_MINI_VAL: tuple[str, ...] = ("scene-0103", "scene-0916")
NUSCENES_MINI_TRAIN: tuple[str, ...] = (
    "scene-0061",
    "scene-0553",
    "scene-0655",
    "scene-0757",
    "scene-0796",
    "scene-1077",
    "scene-1094",
    "scene-1100",
)
_TYPES = {"VEHICLE": AgentType.VEHICLE, "PEDESTRIAN": AgentType.PEDESTRIAN, "CYCLIST": AgentType.CYCLIST}
_INDEX_FILES = ("dataset_summary.pkl", "dataset_mapping.pkl")


@register_source
class ScenarioNetSource(Source):
    """ScenarioNet scenarios under ``root`` (searched recursively).

    Splits: ``all``; ``mini_train`` / ``mini_val`` (nuScenes v1.0-mini, by scene name);
    ``train`` / ``val`` (nuScenes trainval scene lists; need nuscenes-devkit).

    Target selection (for evaluation): agents of ``types`` valid at a keyframe "now" with the full
    6 s future valid and at least ``min_past_valid`` valid past steps; the ego only with
    ``include_ego``.

    Args:
        root: Folder holding the scenario pickles (any depth).
        types: Agent types that may be targets.
        min_past_valid: Minimum valid past steps of a target ("now" included).
        include_ego: Whether the ego may be a target.
        stride: Use every ``stride``-th keyframe as "now".
        min_moving_distance: Minimum path length of a target's whole track (metres; 0 keeps parked
            vehicles, which are 94 % of nuScenes-mini mini_val's windows).
    """

    name = "scenarionet"
    splits = ("all", "mini_train", "mini_val", "train", "val")
    all_agents = True

    def __init__(
        self,
        root: str | Path,
        *,
        types: tuple[AgentType, ...] = (AgentType.VEHICLE,),
        min_past_valid: int = 1,
        include_ego: bool = False,
        stride: int = 1,
        min_moving_distance: float = 0.0,
    ) -> None:
        self.types = as_agent_types(self.name, "types", types)
        self.min_past_valid = as_int(self.name, "min_past_valid", min_past_valid, 1, PAST_STEPS)
        self.include_ego = as_bool(self.name, "include_ego", include_ego)
        self.stride = as_int(self.name, "stride", stride, 1)
        self.min_moving_distance = as_float(self.name, "min_moving_distance", min_moving_distance, 0.0)
        self.root = Path(root)
        if not self.root.exists():
            raise DataError(f"ScenarioNet root {self.root} does not exist")
        if not self.root.is_dir():
            raise DataError(f"ScenarioNet root {self.root} is not a folder")
        self._files, self._unreadable = _index_scenarios(self.root)
        if not self._files:
            raise DataError(f"ScenarioNet root {self.root}: no scenario pickles (*.pkl) found")

    def scene_names(self, split: str) -> list[str]:
        """The scenes of ``split`` found under the root, unreadable files of the split included.

        An unreadable file is listed under a named split when its file name ends with one of the
        split's scene names (ScenarioNet names files ``sd_<dataset>_<version>_<scene>.pkl``), so that
        loading it reports it instead of the scene vanishing; scenes of the split that have no file
        under the root are named in one warning.
        """
        self.check_split(split)
        if split == "all":
            return sorted(self._files)
        wanted = set(_split_scenes(split))
        found = {name for name in self._files if name in wanted}
        named = {stem: _scene_named_by(stem, wanted) for stem in self._unreadable}
        broken = {stem: scene for stem, scene in named.items() if scene is not None}
        absent = wanted - found - set(broken.values())
        if absent:
            shown = ", ".join(sorted(absent)[:5]) + (", ..." if len(absent) > 5 else "")
            warnings.warn(
                f"ScenarioNet root {self.root}: {len(absent)} of the {len(wanted)} scenes of split "
                f"{split!r} have no scenario file there ({shown})",
                stacklevel=2,
            )
        return sorted(found | set(broken))

    def scene_file(self, name: str) -> Path:
        """The pickle file of scene ``name``."""
        if name not in self._files:
            raise DataError(f"ScenarioNet root {self.root}: no scene {name!r}")
        return self._files[name]

    def load_scene(self, name: str) -> Scene:
        path = self.scene_file(name)
        return parse_scenario(load_pickle(path), path, name)

    def windows(self, scene: Scene, split: str) -> list[Window]:
        return select_windows(
            scene,
            types=self.types,
            stride=self.stride,
            require_full_future=True,
            min_past_valid=self.min_past_valid,
            keyframes_only=True,
            include_ego=self.include_ego,
            min_moving_distance=self.min_moving_distance,
        )


def parse_scenario(data: Any, path: Path, name: str | None = None) -> Scene:
    """Turn one unpickled ScenarioNet scenario into a :class:`Scene`.

    Tracks that are malformed or have no valid step are dropped, NaN points are marked invalid;
    both are counted in one warning naming the file.

    Args:
        data: The unpickled scenario dict.
        path: Its file (for messages).
        name: Expected scene name (checked against the scenario's id when given).

    Raises:
        DataError: The scenario is not a ScenarioNet dict, is not 10 Hz, or its ego track is
            missing or unusable.
    """
    if not isinstance(data, dict) or not isinstance(data.get("tracks"), dict):
        raise DataError(f"{path}: not a ScenarioNet scenario (expected a dict with a 'tracks' dict)")
    meta = data.get("metadata")
    if not isinstance(meta, dict):
        raise DataError(f"{path}: not a ScenarioNet scenario (no 'metadata' dict)")
    scene_id = str(data.get("id", meta.get("id", path.stem)))
    if name is not None and scene_id != name:
        raise DataError(f"{path}: holds scene {scene_id!r}, expected {name!r}")
    length = _scenario_length(data, meta, path)
    try:
        rate = float(meta.get("sample_rate", DT))
        timestamps = np.asarray(meta.get("ts", np.arange(length) * DT), dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise DataError(f"{path}: metadata 'sample_rate' / 'ts' are not numbers") from None
    if not np.isclose(rate, DT):
        raise DataError(f"{path}: sample_rate {rate} s; only 10 Hz ({DT} s) scenarios are supported")
    if timestamps.shape != (length,) or not np.isfinite(timestamps).all():
        timestamps = np.arange(length, dtype=np.float64) * DT

    sdc = str(meta.get("sdc_id", ""))
    problems: Counter[str] = Counter()
    ids: list[str] = []
    rows: list[tuple[int, NDArray, NDArray, NDArray, NDArray]] = []
    for track_id, track in data["tracks"].items():
        parsed = _parse_track(track, length, problems)
        if parsed is not None:
            ids.append(str(track_id))
            rows.append(parsed)
    if sdc not in ids:
        reason = "missing" if sdc not in map(str, data["tracks"]) else "unusable (no valid step or malformed)"
        raise DataError(f"{path}: ego track sdc_id={sdc!r} is {reason}")
    ego = ids.index(sdc)
    sizes = np.stack([r[4] for r in rows])
    if sizes[ego, 1] > sizes[ego, 0]:
        sizes[ego, [0, 1]] = sizes[ego, [1, 0]]  # the converter stores the ego's width as its length
    keyframe = np.ones(length, dtype=bool)
    if str(meta.get("dataset", "")).lower() == "nuscenes":
        keyframe = np.arange(length) % KEYFRAME_STRIDE == 0
    if problems:
        detail = ", ".join(f"{count} {what}" for what, count in sorted(problems.items()))
        warnings.warn(f"{path}: {detail}", stacklevel=2)
    try:
        return Scene(
            name=scene_id,
            source="scenarionet",
            timestamps=timestamps,
            agent_ids=tuple(ids),
            agent_types=np.array([r[0] for r in rows], dtype=np.int64),
            sizes=sizes,
            positions=np.stack([r[1] for r in rows]),
            headings=np.stack([r[2] for r in rows]),
            valid=np.stack([r[3] for r in rows]),
            ego_index=ego,
            keyframe=keyframe,
            tags=metadata_tags(meta),
            vector_map=None
            if data.get("map_features") is None
            else LazySceneMap(parse_map_features, data["map_features"], str(path)),
        )
    except DataError as err:
        raise DataError(f"{path}: {err}") from None


def _scenario_length(data: dict[str, Any], meta: dict[str, Any], path: Path) -> int:
    length = data.get("length")
    if length is None and "ts" in meta:
        length = len(meta["ts"])
    try:
        length = int(length)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise DataError(f"{path}: scenario has no valid 'length'") from None
    if length < 1:
        raise DataError(f"{path}: scenario length is {length}")
    return length


def _parse_track(
    track: Any, length: int, problems: Counter[str]
) -> tuple[int, NDArray, NDArray, NDArray, NDArray] | None:
    """(type, positions (T, 2), headings (T,), valid (T,), size (3,)) or None (counted) when unusable."""
    try:
        state = track["state"]
        position = np.asarray(state["position"], dtype=np.float64)
        heading = np.asarray(state["heading"], dtype=np.float64).reshape(-1)
        valid = np.asarray(state["valid"], dtype=np.float64).reshape(-1) > 0.5
        size = [np.asarray(state[k], dtype=np.float64).reshape(-1) for k in ("length", "width", "height")]
    except (KeyError, TypeError, ValueError):
        problems["malformed tracks dropped"] += 1
        return None
    if position.ndim != 2 or position.shape[0] != length or position.shape[1] < 2:
        problems["malformed tracks dropped"] += 1
        return None
    if heading.shape != (length,) or valid.shape != (length,):
        problems["malformed tracks dropped"] += 1
        return None
    xy = position[:, :2]
    finite = np.isfinite(xy).all(axis=1) & np.isfinite(heading)
    if (valid & ~finite).any():
        problems["NaN/inf points masked"] += int((valid & ~finite).sum())
        valid &= finite
    if not valid.any():
        problems["tracks without a valid point dropped"] += 1
        return None
    dims = []
    for values in size:
        per_step = values[valid] if values.shape == (length,) else values
        per_step = per_step[np.isfinite(per_step)]
        dims.append(float(np.median(per_step)) if per_step.size else np.nan)
    box = np.array(dims)
    if not (np.isfinite(box).all() and (box >= 0).all()):
        problems["tracks with a bad size dropped"] += 1
        return None
    agent_type = _TYPES.get(str(track.get("type", "")).upper(), AgentType.OTHER)
    return (
        int(agent_type),
        np.where(valid[:, None], xy, 0.0),
        np.where(valid, heading, 0.0),
        valid,
        box,
    )


def _split_scenes(split: str) -> tuple[str, ...]:
    if split == "mini_val":
        return NUSCENES_MINI_VAL
    if split == "mini_train":
        return NUSCENES_MINI_TRAIN
    try:
        from nuscenes.utils import splits
    except ImportError:
        raise DataError(f"split {split!r} needs nuscenes-devkit (pip install bevtraj[nuscenes])") from None
    return tuple(getattr(splits, split))


def _scene_named_by(stem: str, scenes: set[str]) -> str | None:
    """The scene of ``scenes`` a scenario file stem names (``sd_nuscenes_v1.0-mini_scene-0103``)."""
    if stem in scenes:
        return stem
    return next((scene for scene in sorted(scenes) if stem.endswith(f"_{scene}")), None)


def _index_scenarios(root: Path) -> tuple[dict[str, Path], set[str]]:
    """Scene name -> scenario file under ``root``, from the summaries or (else) the files themselves.

    Files whose scene name is unknown and that cannot be read are listed under their file stem (the
    second return value names them), so that loading them later fails with a clear error instead of
    disappearing silently. Files a summary lists but that are missing are named in one warning.

    Raises:
        DataError: A ``dataset_mapping.pkl`` points outside ``root``.
    """
    files: dict[str, Path] = {}
    unreadable: set[str] = set()
    known: set[Path] = set()
    duplicates: list[str] = []
    missing: list[str] = []
    for summary_path in sorted(root.rglob("dataset_summary.pkl")):
        entries = _summary_entries(summary_path, root)
        for scene_id, path in entries:
            if not path.is_file():
                missing.append(str(path))
                continue
            _add(files, scene_id, path, duplicates)
            known.add(path)
    for path in sorted(root.rglob("*.pkl")):
        if path.name in _INDEX_FILES or path.resolve() in known:
            continue
        try:
            file_id = _scene_id(load_pickle(path))
        except DataError:
            file_id = None
        if file_id is None:
            unreadable.add(path.stem)
        _add(files, file_id if file_id is not None else path.stem, path.resolve(), duplicates)
    if missing:
        warnings.warn(
            f"ScenarioNet root {root}: {len(missing)} scenario files listed in a dataset_summary.pkl "
            f"are missing: {missing[:3]}",
            stacklevel=3,
        )
    if duplicates:
        warnings.warn(
            f"ScenarioNet root {root}: {len(duplicates)} duplicate scenes kept once: {duplicates[:5]}",
            stacklevel=3,
        )
    return files, unreadable


def _summary_entries(summary_path: Path, root: Path) -> list[tuple[str, Path]]:
    """(scene id, resolved file) of every entry of one ``dataset_summary.pkl`` that names its id.

    An unreadable summary or mapping is ignored with a warning (the files are then indexed one by
    one); a mapping entry that leads outside ``root`` is refused.
    """
    folder = summary_path.parent
    mapping_path = folder / "dataset_mapping.pkl"
    try:
        summary = load_pickle(summary_path)
        mapping = load_pickle(mapping_path) if mapping_path.is_file() else {}
    except DataError as err:
        warnings.warn(f"ignoring an unreadable ScenarioNet index: {err}", stacklevel=4)
        return []
    if not isinstance(summary, dict) or not isinstance(mapping, dict):
        warnings.warn(f"ignoring {summary_path}: not a ScenarioNet summary dict", stacklevel=4)
        return []
    inside = Path(os.path.normpath(root.absolute()))
    entries = []
    for file_name, meta in summary.items():
        # Lexical: a "../" in the mapping leaves the root; a symlink the user placed inside it does not.
        path = Path(os.path.normpath((folder / str(mapping.get(file_name, "")) / str(file_name)).absolute()))
        if not path.is_relative_to(inside):
            raise DataError(
                f"{mapping_path}: maps {file_name!r} to {path}, outside the root {root}; refusing to read it"
            )
        scene_id = meta.get("id", meta.get("scenario_id")) if isinstance(meta, dict) else None
        if scene_id is not None:
            entries.append((str(scene_id), path.resolve()))
    return entries


def _scene_id(data: Any) -> str | None:
    if not isinstance(data, dict):
        return None
    meta = data.get("metadata")
    scene_id = data.get("id", meta.get("id") if isinstance(meta, dict) else None)
    return None if scene_id is None else str(scene_id)


def _add(files: dict[str, Path], name: str, path: Path, duplicates: list[str]) -> None:
    if name in files and files[name] != path:
        duplicates.append(f"{name} ({path})")
        return
    files[name] = path
