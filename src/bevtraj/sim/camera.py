"""Six surround pinhole cameras in the nuScenes layout, rendered by ray casting with materials,
sun shading, fog, night lighting (headlights, lamps) and rain (streaks, blur)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from bevtraj.conventions import CAMERA_NAMES
from bevtraj.geometry import SE2
from bevtraj.sim.config import SensorConfig
from bevtraj.sim.raster import Material, WorldRaster
from bevtraj.sim.raycast import base_colors, cast, ground_texture
from bevtraj.sim.scenery import Boxes
from bevtraj.typing import NDArrayF

# name: (x, y, z in the ego frame, yaw in degrees, focal length at 1600 px width) - nuScenes-like.
RIG: dict[str, tuple[float, float, float, float, float]] = {
    "CAM_FRONT": (1.70, 0.00, 1.51, 0.0, 1266.0),
    "CAM_FRONT_RIGHT": (1.55, -0.49, 1.51, -55.0, 1260.0),
    "CAM_FRONT_LEFT": (1.52, 0.49, 1.51, 55.0, 1257.0),
    "CAM_BACK": (0.03, 0.00, 1.57, 180.0, 809.0),
    "CAM_BACK_LEFT": (1.04, 0.48, 1.56, 110.0, 1256.0),
    "CAM_BACK_RIGHT": (1.04, -0.48, 1.56, -110.0, 1259.0),
}
assert tuple(RIG) == CAMERA_NAMES


@dataclass
class Conditions:
    """Scene lighting and weather for rendering."""

    night: bool
    rain: bool
    sun_azimuth: float
    sun_elevation: float


@dataclass
class CameraImage:
    """A rendered view: image (H, W, 3) uint8 and the renderer's id buffer (H, W) int64."""

    image: npt.NDArray[np.uint8]
    instance: npt.NDArray[np.int64]
    depth: NDArrayF


def intrinsics(name: str, cfg: SensorConfig) -> NDArrayF:
    """(3, 3) pinhole matrix of camera ``name`` at the configured resolution."""
    f = RIG[name][4] * cfg.image_width / 1600.0
    fy = f * (cfg.image_height / 900.0) / (cfg.image_width / 1600.0)
    return np.array([[f, 0, cfg.image_width / 2], [0, fy, cfg.image_height / 2], [0, 0, 1.0]])


def cam_to_ego(name: str) -> NDArrayF:
    """(4, 4) camera -> ego (camera frame: x right, y down, z forward)."""
    x, y, z, yaw_deg, _f = RIG[name]
    yaw = np.deg2rad(yaw_deg)
    fwd = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, down, fwd, (x, y, z)
    return m


def render(
    name: str,
    boxes: Boxes,
    raster: WorldRaster,
    ego_pose: SE2,
    cfg: SensorConfig,
    cond: Conditions,
    rng: np.random.Generator,
    heading_of: dict[int, float] | None = None,
) -> CameraImage:
    """Render camera ``name`` on the ego at ``ego_pose``.

    Args:
        name: One of ``CAMERA_NAMES``.
        boxes: Obstacles (the ego excluded).
        raster: Ground rasters.
        ego_pose: Ego pose (ego -> world).
        cfg: Sensor configuration (image size).
        cond: Lighting and weather.
        rng: Noise generator.
        heading_of: Agent instance -> heading, for head/tail lights at night.

    Returns:
        The image with its id buffer and horizontal depth.
    """
    h, w = cfg.image_height, cfg.image_width
    K = intrinsics(name, cfg)
    x, y, z, yaw_deg, _f = RIG[name]
    xn = (np.arange(w) + 0.5 - K[0, 2]) / K[0, 0]
    yn = (np.arange(h) + 0.5 - K[1, 2]) / K[1, 1]
    # Columns left to right have decreasing azimuth; cast them in increasing order.
    az_ego = np.deg2rad(yaw_deg) + np.arctan2(-xn, 1.0)
    slope = -yn[None, :] / np.sqrt(1 + xn[:, None] ** 2)  # (W, H)
    org = ego_pose.apply_points(np.array([x, y]))
    origin = np.array([org[0], org[1], z])
    hits = cast(
        origin,
        (az_ego + ego_pose.theta)[::-1],
        slope[::-1],
        boxes,
        raster,
        cfg.camera_far_m,
        full_circle=False,
    )
    n = w * h
    color = base_colors(hits, boxes)
    sun = np.array(
        [
            np.cos(cond.sun_elevation) * np.cos(cond.sun_azimuth),
            np.cos(cond.sun_elevation) * np.sin(cond.sun_azimuth),
            np.sin(cond.sun_elevation),
        ]
    )
    lam = np.clip(hits.normal @ sun, 0, 1)
    ground = hits.box < 0
    tex = ground_texture(raster, hits.point[:, :2])
    color[ground] *= (1 + 0.06 * tex[ground])[:, None]
    light = np.where(ground, 0.75 + 0.25 * lam, 0.5 + 0.55 * lam)
    mat = hits.material
    # Building windows and vehicle glass from the hit height and the position along the face.
    along = hits.point[:, 0] * -hits.normal[:, 1] + hits.point[:, 1] * hits.normal[:, 0]
    zz = hits.point[:, 2]
    windows = (
        (mat == Material.BUILDING)
        & (hits.normal[:, 2] == 0)
        & (np.mod(zz, 3.2) > 1.0)
        & (np.mod(zz, 3.2) < 2.3)
        & (np.mod(along, 3.0) > 0.7)
        & (np.mod(along, 3.0) < 2.2)
    )
    color[windows] = (70, 82, 100)
    top = np.zeros(n)
    hb = hits.box >= 0
    top[hb] = boxes.z[hits.box[hb], 1]
    vehicle = mat == Material.VEHICLE
    glass = vehicle & (zz > 0.62 * top) & (hits.normal[:, 2] == 0)
    color[glass] = (45, 52, 62)
    tyre = vehicle & (zz < 0.28 * top)
    color[tyre] *= 0.35
    rgb = color * light[:, None]
    # Fog and sky.
    sky_t = np.clip(slope[::-1].reshape(-1) * 2.5, 0, 1)[:, None]
    sky = (1 - sky_t) * np.array([185.0, 205, 230]) + sky_t * np.array([90.0, 135, 205])
    miss = ~np.isfinite(hits.t)
    dist = np.where(miss, 0.0, hits.t)
    fog = (1 - np.exp(-dist / 220.0))[:, None]
    rgb = np.where(miss[:, None], sky, rgb * (1 - fog) + np.array([185.0, 205, 230]) * fog)
    if cond.night:
        ego_inv = ego_pose.inverse()
        p_ego = ego_inv.apply_points(hits.point[:, :2])
        beam = (p_ego[:, 0] > 1.5) & (np.abs(p_ego[:, 1]) < 0.5 * p_ego[:, 0] + 1.5) & ~miss
        head = np.where(beam, 1.3 * np.exp(-np.hypot(p_ego[:, 0], p_ego[:, 1]) / 18.0), 0.0)
        lamp = 0.25 * (np.mod(np.floor(along / 25.0), 2) == 0) * np.exp(-dist / 60.0)
        rgb = np.where(miss[:, None], np.array([8.0, 10, 22]), rgb * (0.1 + head + lamp)[:, None])
        lit_windows = windows & (np.mod(np.floor(along / 3.0) * 7 + np.floor(zz / 3.2) * 3, 5) < 2)
        rgb[lit_windows] = (230, 200, 120)
        if heading_of:
            inst = hits.instance
            lamp_h = vehicle & (zz > 0.3 * top) & (zz < 0.5 * top)
            idx = np.flatnonzero(lamp_h)
            hd = np.array([heading_of.get(int(i), np.nan) for i in inst[idx]])
            facing = hits.normal[idx, 0] * np.cos(hd) + hits.normal[idx, 1] * np.sin(hd)
            rgb[idx[facing > 0.7]] = (255, 250, 225)
            rgb[idx[facing < -0.7]] = (230, 35, 30)
    img = rgb.reshape(w, h, 3)[::-1].transpose(1, 0, 2)  # (H, W, 3), columns left to right
    if cond.rain:
        grey = img.mean(axis=2, keepdims=True)
        img = 0.55 * img + 0.45 * grey
        img = 0.8 * img
        img = (img + np.roll(img, 1, axis=0) + np.roll(img, -1, axis=0)) / 3.0  # vertical blur
        m = int(0.004 * h * w)
        r0, c0 = rng.integers(0, h, m), rng.integers(0, w, m)
        for dr in range(4):
            img[np.clip(r0 + dr, 0, h - 1), c0] += 35.0
    img = img + rng.normal(0, 2.0, img.shape)
    inst = hits.instance.reshape(w, h)[::-1].T
    depth = hits.t.reshape(w, h)[::-1].T
    return CameraImage(np.clip(img, 0, 255).astype(np.uint8), inst.copy(), depth.copy())
