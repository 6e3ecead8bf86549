"""The data contract: ``Scene`` (one log), ``Sample`` (one window, numpy), ``Batch`` (stacked tensors).

Shapes use: A = agents in a scene, T = scene steps (10 Hz), N = agent slots per sample
(``MAX_AGENTS``), P = LiDAR points, V = cameras (6, ``CAMERA_NAMES`` order), K = modes.
The prose version, with frames and units, is docs/contract.md.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from bevtraj.conventions import (
    CAMERA_NAMES,
    FUTURE_STEPS,
    NUM_AGENT_FEATURES,
    PAST_STEPS,
    AgentType,
)
from bevtraj.errors import InputError
from bevtraj.typing import NDArray

if TYPE_CHECKING:
    from bevtraj.data.vector_map import LazySceneMap, SceneMap


MAX_COORDINATE_M = 1e8
"""Largest world coordinate accepted (100,000 km): beyond it positions are not metres in a local frame
and float arithmetic would silently lose the motion (a track at 1e308 m scores a perfect 0)."""


class DataError(InputError):
    """Bad input data: the message names the file or scene and what is wrong."""


@dataclass(frozen=True)
class CameraFrame:
    """One camera image with its calibration.

    Attributes:
        name: Camera name (one of ``CAMERA_NAMES``).
        image: (H, W, 3) uint8 RGB.
        intrinsics: (3, 3) pinhole matrix of ``image`` (after any resize applied by the source).
        cam_to_ego: (4, 4) camera -> ego frame at "now" (camera frame: x right, y down, z forward).
    """

    name: str
    image: NDArray
    intrinsics: NDArray
    cam_to_ego: NDArray

    def __post_init__(self) -> None:
        if self.image.ndim != 3 or self.image.shape[2] != 3 or self.image.dtype != np.uint8:
            raise DataError(
                f"camera {self.name}: image must be (H, W, 3) uint8, "
                f"got {self.image.shape} {self.image.dtype}"
            )
        if self.intrinsics.shape != (3, 3) or self.cam_to_ego.shape != (4, 4):
            raise DataError(f"camera {self.name}: intrinsics must be (3, 3) and cam_to_ego (4, 4)")
        if not (np.isfinite(self.intrinsics).all() and np.isfinite(self.cam_to_ego).all()):
            raise DataError(f"camera {self.name}: calibration has NaN or inf")


@dataclass(frozen=True)
class SensorFrame:
    """Sensor input at one scene step, already in the ego frame of that step.

    Attributes:
        lidar: (P, 5) float32 points (x, y, z, intensity, time_lag >= 0 s), sweeps aggregated and
            ego-motion compensated into the ego frame of this step.
        cameras: The available cameras (any subset of ``CAMERA_NAMES``).
    """

    lidar: NDArray
    cameras: tuple[CameraFrame, ...] = ()

    def __post_init__(self) -> None:
        if self.lidar.ndim != 2 or self.lidar.shape[1] != 5:
            raise DataError(f"lidar must be (P, 5) (x, y, z, intensity, time_lag), got {self.lidar.shape}")


@dataclass(frozen=True)
class Scene:
    """Map-free world record of one log, on a 10 Hz timeline.

    Attributes:
        name: Unique scene name (e.g. ``scene-0103``).
        source: Source name (``sim``, ``nuscenes``, ``av2``, ``scenarionet``).
        timestamps: (T,) float64 seconds, 10 Hz.
        agent_ids: A agent ids (the ego included).
        agent_types: (A,) int, ``AgentType`` values.
        sizes: (A, 3) length, width, height in metres.
        positions: (A, T, 2) float64 world-frame x, y (undefined where invalid).
        headings: (A, T) float64 world-frame yaw (radians).
        valid: (A, T) bool.
        ego_index: Row of the ego in the agent arrays.
        keyframe: (T,) bool, True where the step is a real measurement (all True at native
            10 Hz; every 5th step for nuScenes keyframes upsampled to 10 Hz).
        sensors: Scene step -> sensor frame (may be lazy; only steps with sensor data).
        bev_labels: Scene step -> (len(BEVClass), H, W) uint8 semantic raster in that step's ego frame.
        lanes: Vector lane centrelines (world frame, each (L, 2)); map-based baselines only.
        tags: Scenario tags (``SCENE_TAGS``).
        vector_map: The scene's vector map (world frame: polylines, types, lane graph), possibly
            built on first use (:mod:`bevtraj.data.vector_map`), or None; map-based baselines only.
    """

    name: str
    source: str
    timestamps: NDArray
    agent_ids: tuple[str, ...]
    agent_types: NDArray
    sizes: NDArray
    positions: NDArray
    headings: NDArray
    valid: NDArray
    ego_index: int
    keyframe: NDArray
    sensors: Mapping[int, SensorFrame] = field(default_factory=dict)
    bev_labels: Mapping[int, NDArray] = field(default_factory=dict)
    lanes: tuple[NDArray, ...] = ()
    tags: frozenset[str] = frozenset()
    vector_map: SceneMap | LazySceneMap | None = None

    def __post_init__(self) -> None:
        a, t = len(self.agent_ids), len(self.timestamps)
        where = f"scene {self.name!r} ({self.source})"
        expect = {
            "agent_types": (a,),
            "sizes": (a, 3),
            "positions": (a, t, 2),
            "headings": (a, t),
            "valid": (a, t),
            "keyframe": (t,),
        }
        for name, shape in expect.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise DataError(f"{where}: {name} has shape {got}, expected {shape}")
        if not 0 <= self.ego_index < a:
            raise DataError(f"{where}: ego_index {self.ego_index} outside 0..{a - 1}")
        if len(set(self.agent_ids)) != a:
            raise DataError(f"{where}: duplicate agent ids")
        valid = np.asarray(self.valid, dtype=bool)
        if not np.isfinite(self.positions[valid]).all() or not np.isfinite(self.headings[valid]).all():
            raise DataError(f"{where}: NaN or inf in a valid position or heading")
        far = np.abs(np.where(valid[..., None], self.positions, 0.0)).max(axis=(1, 2), initial=0.0)
        if (far > MAX_COORDINATE_M).any():
            row = int(np.argmax(far))
            raise DataError(
                f"{where}: agent {self.agent_ids[row]!r} has a valid position {far[row]:.3g} m from the "
                f"origin (more than {MAX_COORDINATE_M:.0e} m; not metres in a local frame?)"
            )
        if not np.isfinite(self.sizes).all() or (self.sizes < 0).any():
            raise DataError(f"{where}: sizes must be finite and non-negative")
        if t > 1 and not (np.diff(self.timestamps) > 0).all():
            raise DataError(f"{where}: timestamps are not strictly increasing")
        known = {int(v) for v in AgentType}
        if not set(np.unique(self.agent_types).tolist()) <= known:
            raise DataError(
                f"{where}: unknown agent type codes {sorted(set(self.agent_types.tolist()) - known)}"
            )

    @property
    def num_steps(self) -> int:
        return len(self.timestamps)

    @property
    def num_agents(self) -> int:
        return len(self.agent_ids)


@dataclass(frozen=True)
class Window:
    """One (scene, time, target) prediction window, chosen by a source's target selection."""

    scene: str
    time_index: int
    target_index: int


@dataclass
class Sample:
    """One window as numpy arrays; all trajectories in the target frame.

    Attributes:
        sample_id: ``<scene>/<time_index>/<target_id>``.
        scene: Scene name.
        time_index: Scene step of "now".
        target_id: Agent id of the target.
        agent_ids: N slot ids ("" for padding); slot 0 is the target.
        agent_types: (N,) int64 (``AgentType``; 3 for padding).
        agent_mask: (N,) bool, True for a real agent.
        ego_slot: Slot of the ego among the agents (-1 when the ego is not among them).
        agents_past: (N, PAST_STEPS, NUM_AGENT_FEATURES) float32 (``AgentFeature`` columns).
        agents_past_valid: (N, PAST_STEPS) bool.
        agents_future: (N, FUTURE_STEPS, 4) float32 x, y, vx, vy.
        agents_future_valid: (N, FUTURE_STEPS) bool.
        future_keyframe: (FUTURE_STEPS,) bool, True where the target's GT is a real measurement.
        target_to_ego: (3,) float64 pose of the target frame in the ego frame.
        target_world: (3,) float64 pose of the target frame in the world frame.
        lidar: (P, 5) float32 points in the ego frame, or None.
        images: (V, 3, H, W) uint8, or None; missing cameras are zeros with camera_valid False.
        intrinsics: (V, 3, 3) float32, or None.
        cam_to_ego: (V, 4, 4) float32, or None.
        camera_valid: (V,) bool, or None.
        bev_labels: (C, H, W) uint8 semantic raster in the ego frame, or None.
        tags: Scenario tags.
        map_polylines: (M, P, 2) float32 target-frame x, y of the vector map's polyline pieces
            (ego-centred crop, :mod:`bevtraj.data.map_crop`), or None when no map was asked for.
        map_points_valid: (M, P) bool, or None.
        map_types: (M,) int64 ``MapType`` (OTHER for padding), or None.
        map_mask: (M,) bool, True for a real polyline, or None.
        map_successors: (M, S) int64 slots of the pieces continuing each lane piece (-1 = none),
            or None.
    """

    sample_id: str
    scene: str
    time_index: int
    target_id: str
    agent_ids: tuple[str, ...]
    agent_types: NDArray
    agent_mask: NDArray
    ego_slot: int
    agents_past: NDArray
    agents_past_valid: NDArray
    agents_future: NDArray
    agents_future_valid: NDArray
    future_keyframe: NDArray
    target_to_ego: NDArray
    target_world: NDArray
    lidar: NDArray | None = None
    images: NDArray | None = None
    intrinsics: NDArray | None = None
    cam_to_ego: NDArray | None = None
    camera_valid: NDArray | None = None
    bev_labels: NDArray | None = None
    tags: frozenset[str] = frozenset()
    map_polylines: NDArray | None = None
    map_points_valid: NDArray | None = None
    map_types: NDArray | None = None
    map_mask: NDArray | None = None
    map_successors: NDArray | None = None

    def __post_init__(self) -> None:
        n = len(self.agent_ids)
        checks = {
            "agents_past": (n, PAST_STEPS, NUM_AGENT_FEATURES),
            "agents_past_valid": (n, PAST_STEPS),
            "agents_future": (n, FUTURE_STEPS, 4),
            "agents_future_valid": (n, FUTURE_STEPS),
            "future_keyframe": (FUTURE_STEPS,),
            "agent_mask": (n,),
            "agent_types": (n,),
            "target_to_ego": (3,),
            "target_world": (3,),
        }
        for name, shape in checks.items():
            if np.shape(getattr(self, name)) != shape:
                raise DataError(
                    f"sample {self.sample_id}: {name} has shape {np.shape(getattr(self, name))}, "
                    f"expected {shape}"
                )
        if self.images is not None and self.images.shape[0] != len(CAMERA_NAMES):
            raise DataError(f"sample {self.sample_id}: images must hold {len(CAMERA_NAMES)} cameras")


@dataclass
class Batch:
    """Stacked samples as tensors (B = batch size). Field meanings as in :class:`Sample`.

    Attributes:
        agents_past: (B, N, PAST_STEPS, F) float32.
        agents_past_valid: (B, N, PAST_STEPS) bool.
        agents_future: (B, N, FUTURE_STEPS, 4) float32.
        agents_future_valid: (B, N, FUTURE_STEPS) bool.
        agent_mask: (B, N) bool.
        agent_types: (B, N) int64.
        ego_slot: (B,) int64 (-1 = ego not among the agents).
        future_keyframe: (B, FUTURE_STEPS) bool.
        target_to_ego: (B, 3) float32.
        target_world: (B, 3) float64.
        lidar: (B, P, 5) float32, zero padded, or None.
        lidar_mask: (B, P) bool, or None.
        images: (B, V, 3, H, W) uint8, or None.
        intrinsics: (B, V, 3, 3) float32, or None.
        cam_to_ego: (B, V, 4, 4) float32, or None.
        camera_valid: (B, V) bool, or None.
        bev_labels: (B, C, H, W) uint8, or None.
        bev_features: (B, C, H, W) float32 precomputed BEV features, or None.
        map_polylines: (B, M, P, 2) float32, or None (and so are the other ``map_*`` fields).
        map_points_valid: (B, M, P) bool, or None.
        map_types: (B, M) int64, or None.
        map_mask: (B, M) bool, or None.
        map_successors: (B, M, S) int64 (-1 = none), or None.
        sample_ids, scenes, target_ids, time_indices, tags: per-sample metadata lists.
    """

    agents_past: torch.Tensor
    agents_past_valid: torch.Tensor
    agents_future: torch.Tensor
    agents_future_valid: torch.Tensor
    agent_mask: torch.Tensor
    agent_types: torch.Tensor
    ego_slot: torch.Tensor
    future_keyframe: torch.Tensor
    target_to_ego: torch.Tensor
    target_world: torch.Tensor
    lidar: torch.Tensor | None = None
    lidar_mask: torch.Tensor | None = None
    images: torch.Tensor | None = None
    intrinsics: torch.Tensor | None = None
    cam_to_ego: torch.Tensor | None = None
    camera_valid: torch.Tensor | None = None
    bev_labels: torch.Tensor | None = None
    bev_features: torch.Tensor | None = None
    map_polylines: torch.Tensor | None = None
    map_points_valid: torch.Tensor | None = None
    map_types: torch.Tensor | None = None
    map_mask: torch.Tensor | None = None
    map_successors: torch.Tensor | None = None
    sample_ids: list[str] = field(default_factory=list)
    scenes: list[str] = field(default_factory=list)
    target_ids: list[str] = field(default_factory=list)
    time_indices: list[int] = field(default_factory=list)
    tags: list[frozenset[str]] = field(default_factory=list)

    @property
    def batch_size(self) -> int:
        return int(self.agents_past.shape[0])

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Batch:
        """A copy with every tensor on ``device`` (metadata shared)."""
        moved: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            moved[f.name] = (
                value.to(device, non_blocking=non_blocking) if isinstance(value, torch.Tensor) else value
            )
        return Batch(**moved)

    def select(self, index: torch.Tensor) -> Batch:
        """The samples ``index`` (a (M,) int64 tensor) as a batch of M, metadata included."""
        rows = [int(i) for i in index.tolist()]
        picked: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, torch.Tensor):
                picked[f.name] = value.index_select(0, index.to(value.device))
            elif isinstance(value, list) and len(value) == self.batch_size:
                picked[f.name] = [value[i] for i in rows]
            else:
                picked[f.name] = value
        return Batch(**picked)

    def frame_index(self) -> tuple[torch.Tensor, torch.Tensor] | None:
        """Windows that share a sensor frame (same scene and time): ``(first, frames)``.

        ``first`` (F,) is the first window of each distinct frame, ``frames`` (B,) the frame of every
        window, so ``first[frames]`` is a window of the same frame as each window. None when every
        window has its own frame or the batch has no scene / time metadata.
        """
        b = self.batch_size
        if len(self.scenes) != b or len(self.time_indices) != b:
            return None
        seen: dict[tuple[str, int], int] = {}
        keys = zip(self.scenes, self.time_indices, strict=True)
        frames = [seen.setdefault((s, int(t)), len(seen)) for s, t in keys]
        if len(seen) == b:
            return None
        first = [0] * len(seen)
        for i in reversed(range(b)):
            first[frames[i]] = i
        device = self.agents_past.device
        return torch.tensor(first, device=device), torch.tensor(frames, device=device)

    def pin_memory(self) -> Batch:
        """Pinned copy, used by ``DataLoader(pin_memory=True)``."""
        pinned: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            pinned[f.name] = value.pin_memory() if isinstance(value, torch.Tensor) else value
        return Batch(**pinned)
