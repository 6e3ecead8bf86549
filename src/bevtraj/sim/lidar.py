"""The spinning LiDAR: one sweep by ray casting, multi-sweep aggregation into the current ego frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from bevtraj.conventions import DT
from bevtraj.geometry import SE2
from bevtraj.sim.config import SensorConfig
from bevtraj.sim.raster import INTENSITY, WorldRaster
from bevtraj.sim.raycast import cast
from bevtraj.sim.scenery import Boxes
from bevtraj.typing import NDArrayF

LIDAR_MOUNT = (0.94, 0.0)
"""LiDAR x, y in the ego frame (nuScenes LIDAR_TOP is about 0.94 m ahead of the rear axle)."""


@dataclass
class Sweep:
    """One sweep in the ego frame of its own time.

    Attributes:
        points: (P, 4) float32 x, y, z, intensity (0..255).
        instance: (P,) int64 id of the hit object (``raycast.NO_INSTANCE`` for ground and noise).
    """

    points: npt.NDArray[np.float32]
    instance: npt.NDArray[np.int64]


def beam_slopes(cfg: SensorConfig) -> NDArrayF:
    """(beams,) dz/dt of the beams, lowest first."""
    lo, hi = cfg.lidar_elevation_deg
    return np.tan(np.deg2rad(np.linspace(lo, hi, cfg.lidar_beams)))


def render_sweep(
    boxes: Boxes,
    raster: WorldRaster,
    ego_pose: SE2,
    cfg: SensorConfig,
    rng: np.random.Generator,
    rain: bool,
) -> Sweep:
    """Cast one full revolution from the ego at ``ego_pose`` (ego -> world).

    Args:
        boxes: Obstacles of that instant (the ego's own box excluded).
        raster: Ground rasters.
        ego_pose: Ego pose at the sweep time.
        cfg: Sensor configuration.
        rng: Noise generator.
        rain: Rain adds dropout, range noise and near clutter.

    Returns:
        The sweep in that instant's ego frame.
    """
    cols = cfg.lidar_columns
    az_ego = np.arange(cols) * (2 * np.pi / cols) - np.pi
    slopes = np.broadcast_to(beam_slopes(cfg)[None], (cols, cfg.lidar_beams))
    mount = ego_pose.apply_points(np.array(LIDAR_MOUNT))
    origin = np.array([mount[0], mount[1], cfg.lidar_height_m])
    horiz = cfg.lidar_max_range_m
    hits = cast(origin, az_ego + ego_pose.theta, slopes, boxes, raster, horiz, full_circle=True)
    k = slopes.reshape(-1)
    rng_3d = hits.t * np.sqrt(1 + k**2)
    keep = np.isfinite(hits.t) & (rng_3d <= cfg.lidar_max_range_m)
    dropout = cfg.lidar_dropout + (0.25 if rain else 0.0)
    keep &= rng.random(len(keep)) >= dropout
    idx = np.flatnonzero(keep)
    sigma = cfg.lidar_range_noise_m + (0.04 if rain else 0.0)
    direction = (hits.point[idx] - origin) / np.maximum(rng_3d[idx, None], 1e-6)
    noisy = hits.point[idx] + direction * rng.normal(0.0, sigma, size=(len(idx), 1))
    cos_inc = np.abs(np.sum(direction * hits.normal[idx], axis=1))
    inten = INTENSITY[hits.material[idx]] * (0.55 + 0.45 * cos_inc) + rng.normal(0, 1.5, len(idx))
    inten = np.clip(inten * (0.8 if rain else 1.0), 0, 255)
    xy_ego = ego_pose.inverse().apply_points(noisy[:, :2])
    pts = np.column_stack((xy_ego, noisy[:, 2], inten)).astype(np.float32)
    inst = hits.instance[idx]
    if rain:
        # Returns off rain drops close to the sensor.
        m = int(0.004 * len(keep))
        r = rng.uniform(1.5, 6.0, m)
        a = rng.uniform(-np.pi, np.pi, m)
        e = rng.uniform(-0.3, 0.2, m)
        clutter = np.column_stack(
            (LIDAR_MOUNT[0] + r * np.cos(a), r * np.sin(a), cfg.lidar_height_m + r * e, rng.uniform(0, 4, m))
        ).astype(np.float32)
        pts = np.concatenate((pts, clutter))
        inst = np.concatenate((inst, np.full(m, -(2**31), dtype=np.int64)))
    return Sweep(pts, inst)


def aggregate(sweeps: list[Sweep], poses: list[SE2]) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.int64]]:
    """Move sweeps (newest first) into the ego frame of the newest one, with time lags.

    Args:
        sweeps: Sweeps at steps t, t-1, ... each in its own ego frame.
        poses: Ego poses (ego -> world) of those sweeps.

    Returns:
        (P, 5) float32 x, y, z, intensity, time_lag (s) in the ego frame at t, and (P,) instances.
    """
    now_inv = poses[0].inverse()
    out, inst = [], []
    for lag, (sweep, pose) in enumerate(zip(sweeps, poses, strict=True)):
        rel = now_inv @ pose
        xy = rel.apply_points(sweep.points[:, :2].astype(np.float64))
        lag_col = np.full((len(xy), 1), lag * DT)
        out.append(np.column_stack((xy, sweep.points[:, 2:4], lag_col)).astype(np.float32))
        inst.append(sweep.instance)
    return np.concatenate(out), np.concatenate(inst)
