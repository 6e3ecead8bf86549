"""The ``Scene`` record of one world of :mod:`bevtraj.sim`: tracks, lanes, sensors and BEV labels."""

from __future__ import annotations

import numpy as np

from bevtraj.conventions import CAMERA_NAMES, DT
from bevtraj.data.schema import CameraFrame, Scene, SensorFrame
from bevtraj.data.vector_map import LazySceneMap, lanes_map
from bevtraj.sim.camera import cam_to_ego, intrinsics
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.world import World, build_world


def sensor_frame(world: World, t: int) -> SensorFrame:
    """The LiDAR sweep (ego frame) and the six camera images of ``world`` at step ``t``."""
    cfg = world.config.sensors
    lidar = world.render_lidar(t)[0] if cfg.lidar else np.zeros((0, 5), np.float32)
    cams: tuple[CameraFrame, ...] = ()
    if cfg.cameras:
        cams = tuple(
            CameraFrame(
                name,
                view.image,
                intrinsics(name, cfg).astype(np.float32),
                cam_to_ego(name).astype(np.float32),
            )
            for name, view in zip(CAMERA_NAMES, world.render_cameras(t), strict=True)
        )
    return SensorFrame(lidar, cams)


def world_scene(world: World, name: str, sensors: bool = True) -> Scene:
    """The ``Scene`` record of ``world``; sensors and BEV labels at ``config.sensor_steps()``.

    The tracks are the world's annotations (``world.labels``: visible agents only, 2 Hz keyframes
    interpolated in that mode), zero where not annotated; the sensors render every agent that
    exists. The BEV labels are the map (drivable area, crosswalks, walkways, lane dividers) from the
    true world, so they do not depend on what was annotated.
    """
    tr, lab = world.tracks, world.labels
    steps = world.config.sensor_steps()
    frames = {t: sensor_frame(world, t) for t in steps} if sensors else {}
    ids = tuple("ego" if i == tr.ego else f"{'vpco'[min(int(k), 3)]}{i:03d}" for i, k in enumerate(tr.types))
    positions = np.where(lab.valid[..., None], lab.positions, 0.0)
    lanes = tuple(ln.xy.astype(np.float64) for ln in world.network.lanes)
    return Scene(
        name=name,
        source="sim",
        timestamps=np.arange(world.config.num_steps, dtype=np.float64) * DT,
        agent_ids=ids,
        agent_types=tr.types.astype(np.int64),
        sizes=tr.sizes.astype(np.float64),
        positions=positions,
        headings=np.where(lab.valid, lab.headings, 0.0),
        valid=lab.valid.copy(),
        ego_index=int(tr.ego),
        keyframe=lab.keyframe.copy(),
        sensors=frames,
        bev_labels={t: world.bev_label(t) for t in steps},
        lanes=lanes,
        tags=world.tags,
        vector_map=LazySceneMap(lanes_map, lanes, f"sim scene {name}"),
    )


def generate_scene(seed: int, config: WorldConfig, name: str | None = None, sensors: bool = True) -> Scene:
    """Generate scene ``seed`` with sensors and labels (see :class:`bevtraj.sim.world.World`)."""
    return world_scene(build_world(seed, config), name or f"sim-{seed:08d}", sensors=sensors)
