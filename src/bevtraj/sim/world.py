"""One scene of the embedded world from a seed: roads, scenery, traffic, sensors, labels.

Sensors see the true world (``World.tracks``: every agent wherever it exists); the annotations
(``World.labels``: which agent is labelled at which step, and where) follow what the ego's LiDAR
saw (:mod:`bevtraj.sim.visibility`). The ``Scene`` record of a world is built by the data source
(:mod:`bevtraj.data.sources.sim.scene`).

Each stage draws from its own child of ``SeedSequence(seed)``, so the same seed gives the same
bytes, and turning sensors off does not change the traffic. Traffic that breaks an invariant is
redrawn, and a layout that cannot carry valid traffic is redrawn from a derived sub-seed (see
``_layout``): generation never fails and never writes an invalid world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevtraj.conventions import CAMERA_NAMES, AgentType
from bevtraj.geometry import SE2
from bevtraj.sim.camera import CameraImage, Conditions, render
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.lidar import aggregate, render_sweep
from bevtraj.sim.raster import BASE_COLOR, Material, WorldRaster, bev_labels, build_raster
from bevtraj.sim.roads import RoadNetwork, build_network
from bevtraj.sim.scenery import Boxes, Scenery, build_scenery
from bevtraj.sim.traffic import Tracks, simulate
from bevtraj.sim.validate import traffic_problems
from bevtraj.sim.visibility import Labels, annotate

_AGENT_MATERIAL = {
    AgentType.VEHICLE: Material.VEHICLE,
    AgentType.PEDESTRIAN: Material.PEDESTRIAN,
    AgentType.CYCLIST: Material.CYCLIST,
    AgentType.OTHER: Material.BARRIER,
}
"""Material of an agent by type; static agents (cones, barriers) bring their own."""
_PALETTE = np.array(
    [
        [200, 200, 205],
        [30, 30, 35],
        [150, 20, 25],
        [20, 50, 120],
        [120, 125, 130],
        [230, 230, 230],
        [90, 60, 40],
        [40, 90, 60],
        [210, 170, 40],
    ],
    dtype=np.float32,
)


@dataclass
class World:
    """Everything generated for one seed before sensors are rendered.

    ``tracks`` are the true states (what the sensors render, kept for debugging); ``labels`` are
    the annotations the ``Scene`` carries (a subset of the existing steps, see ``visibility``).
    """

    seed: int
    config: WorldConfig
    network: RoadNetwork
    raster: WorldRaster
    scenery: Scenery
    tracks: Tracks
    tags: frozenset[str]
    conditions: Conditions
    agent_colors: np.ndarray
    agent_materials: np.ndarray
    labels: Labels

    def ego_pose(self, t: int) -> SE2:
        e = self.tracks.ego
        x, y = self.tracks.positions[e, t]
        return SE2(float(x), float(y), float(self.tracks.headings[e, t]))

    def boxes_at(self, t: int, include_ego: bool = False) -> Boxes:
        """Static boxes plus every agent valid at step ``t`` (instance = agent row)."""
        agents = self.tracks.boxes_at(t, include_ego, self.agent_materials, self.agent_colors)
        return Boxes.concat([self.scenery.boxes, agents])

    def render_lidar(self, t: int) -> tuple[np.ndarray, np.ndarray]:
        """(P, 5) aggregated multi-sweep points in the ego frame at ``t`` and (P,) instances."""
        cfg = self.config.sensors
        rng = _rng(self.seed, 3, t)
        sweeps, poses = [], []
        for lag in range(cfg.lidar_sweeps):
            step = max(t - lag, 0)
            pose = self.ego_pose(step)
            sweeps.append(render_sweep(self.boxes_at(step), self.raster, pose, cfg, rng, "rain" in self.tags))
            poses.append(pose)
        return aggregate(sweeps, poses)

    def render_cameras(self, t: int) -> list[CameraImage]:
        cfg = self.config.sensors
        rng = _rng(self.seed, 4, t)
        boxes = self.boxes_at(t)
        heading_of = {
            int(r): float(self.tracks.headings[r, t]) for r in np.flatnonzero(self.tracks.valid[:, t])
        }
        return [
            render(name, boxes, self.raster, self.ego_pose(t), cfg, self.conditions, rng, heading_of)
            for name in CAMERA_NAMES
        ]

    def bev_label(self, t: int) -> np.ndarray:
        return bev_labels(self.raster, self.ego_pose(t), self.config.bev_grid)


LAYOUT_TRIES = 8
"""Road layouts drawn for one seed (the first from the seed itself, then derived sub-seeds)."""
TRAFFIC_TRIES = 5
"""Traffic draws per layout before the layout counts as unable to host an ego."""


def _rng(seed: int, stage: int, step: int = 0, *sub: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, stage, step, *sub]))


def _layout(
    seed: int, config: WorldConfig, construction: bool
) -> tuple[RoadNetwork, WorldRaster, Scenery, Tracks]:
    """Roads, scenery and traffic of scene ``seed``.

    A traffic draw that breaks an invariant (see ``validate``) is redrawn; a layout that gets no
    valid traffic (e.g. cannot host an ego) in ``TRAFFIC_TRIES`` draws is redrawn from the derived
    sub-seed ``(seed, k)``, k = 1, 2, ..., so every seed still gives one fixed, valid world.
    """
    for k in range(LAYOUT_TRIES):
        sub = () if k == 0 else (k,)
        try:
            net = build_network(_rng(seed, 1, 0, *sub), config)
        except RuntimeError:
            continue
        raster = build_raster(net, config)
        scenery = build_scenery(net, raster, config, _rng(seed, 2, 0, *sub), construction)
        for attempt in range(TRAFFIC_TRIES):
            try:
                tracks = simulate(net, scenery, config, _rng(seed, 5, attempt, *sub))
            except RuntimeError:
                continue
            if not traffic_problems(tracks, raster, config):
                return net, raster, scenery, tracks
    raise RuntimeError(f"sim: scene {seed}: no valid traffic in {LAYOUT_TRIES} road layouts")


def build_world(seed: int, config: WorldConfig) -> World:
    """Generate roads, scenery and traffic of scene ``seed`` (no sensors yet).

    Args:
        seed: Non-negative scene seed.
        config: World configuration.

    Returns:
        The world.
    """
    if seed < 0:
        raise ValueError(f"sim: scene seed must be >= 0, got {seed}")
    cond_rng = _rng(seed, 0)
    rain = bool(cond_rng.random() < config.p_rain)
    night = bool(cond_rng.random() < config.p_night)
    construction = bool(cond_rng.random() < config.p_construction)
    cond = Conditions(night, rain, float(cond_rng.uniform(-np.pi, np.pi)), float(cond_rng.uniform(0.4, 1.0)))
    net, raster, scenery, tracks = _layout(seed, config, construction)
    tags = set()
    if rain:
        tags.add("rain")
    if night:
        tags.add("night")
    if scenery.construction:
        tags.add("construction")
    if tracks.heavy:
        tags.add("heavy_traffic")
    crng = _rng(seed, 6)
    colors = _PALETTE[crng.integers(0, len(_PALETTE), len(tracks.types))] * crng.uniform(
        0.85, 1.15, (len(tracks.types), 1)
    ).astype(np.float32)
    ped = tracks.types == AgentType.PEDESTRIAN
    colors[ped] = BASE_COLOR[Material.PEDESTRIAN] * crng.uniform(0.6, 1.3, (int(ped.sum()), 3))
    cyc = tracks.types == AgentType.CYCLIST
    colors[cyc] = BASE_COLOR[Material.CYCLIST]
    mats = np.array([_AGENT_MATERIAL[AgentType(int(k))] for k in tracks.types], dtype=np.uint8)
    # The scenery's static agents are the last rows (see ``simulate``): cones and barriers keep
    # their own material and colour (orange cones, red barriers).
    st = scenery.statics
    first = len(tracks.types) - len(st)
    if len(st):
        if not np.array_equal(tracks.types[first:], st.kind):
            raise RuntimeError("sim: the static agents are not the last rows of the tracks")
        mats[first:] = st.material
        other = np.flatnonzero(st.kind == AgentType.OTHER)
        colors[first + other] = BASE_COLOR[st.material[other]]
    return World(
        seed,
        config,
        net,
        raster,
        scenery,
        tracks,
        frozenset(tags),
        cond,
        np.clip(colors, 0, 255).astype(np.float32),
        mats,
        annotate(tracks, scenery.boxes, config, _rng(seed, 7)),
    )
