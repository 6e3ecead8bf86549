"""LiDAR and cameras agree with the world geometry and with each other."""

from __future__ import annotations

import numpy as np

from bevtraj.conventions import CAMERA_NAMES, BEVClass
from bevtraj.sim.camera import cam_to_ego, intrinsics
from bevtraj.sim.lidar import render_sweep
from bevtraj.sim.raster import CURB_HEIGHT_M, Material
from bevtraj.sim.raycast import NO_INSTANCE


def _in_box(points_xy, z, boxes, k, pad):
    c, s = np.cos(boxes.yaw[k]), np.sin(boxes.yaw[k])
    rel = points_xy - boxes.center[k]
    lx, ly = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
    return (
        (np.abs(lx) <= boxes.half[k, 0] + pad)
        & (np.abs(ly) <= boxes.half[k, 1] + pad)
        & (z >= boxes.z[k, 0] - pad)
        & (z <= boxes.z[k, 1] + pad)
    )


def _sweep(world, t):
    pose = world.ego_pose(t)
    boxes = world.boxes_at(t)
    sweep = render_sweep(boxes, world.raster, pose, world.config.sensors, np.random.default_rng(0), False)
    world_xy = pose.apply_points(sweep.points[:, :2].astype(np.float64))
    return pose, boxes, sweep, world_xy


def test_lidar_hits_agree_with_geometry(clean_world) -> None:
    t = clean_world.config.sensor_steps()[0]
    _pose, boxes, sweep, wxy = _sweep(clean_world, t)
    z = sweep.points[:, 2].astype(np.float64)
    on_agent = sweep.instance >= 0
    assert on_agent.sum() > 20
    for a in np.unique(sweep.instance[on_agent]):
        k = int(np.flatnonzero(boxes.instance == a)[0])
        sel = sweep.instance == a
        assert _in_box(wxy[sel], z[sel], boxes, k, 0.02).all(), f"agent {a}: points outside its box"
    ground = sweep.instance == NO_INSTANCE
    assert ground.sum() > 1000
    assert np.all((z[ground] > -0.01) & (z[ground] < CURB_HEIGHT_M + 0.01))
    road = ground & (clean_world.raster.material_at(wxy) == Material.ASPHALT)
    assert np.abs(z[road]).max() < 0.01
    solid = np.flatnonzero(np.isin(boxes.material, [Material.BUILDING, Material.WALL]))
    assert len(solid)
    for k in solid:
        assert not _in_box(wxy, z, boxes, k, -0.05).any(), "a LiDAR point lies inside a building or wall"
    # Paint is brighter than asphalt: lane markings show up in the intensity channel.
    mat = clean_world.raster.material_at(wxy)
    paint = ground & (mat == Material.PAINT_WHITE)
    if paint.sum() > 5:
        assert np.median(sweep.points[paint, 3]) > 3 * np.median(sweep.points[road, 3])


def test_camera_sees_lidar_points_on_the_same_vehicle(clean_world) -> None:
    cfg = clean_world.config.sensors
    checked = agreed = 0
    for t in clean_world.config.sensor_steps():
        _pose, _boxes, sweep, _ = _sweep(clean_world, t)
        cams = clean_world.render_cameras(t)
        on_agent = sweep.instance >= 0
        pts = np.column_stack((sweep.points[on_agent, :3], np.ones(int(on_agent.sum()))))
        inst = sweep.instance[on_agent]
        for name, view in zip(CAMERA_NAMES, cams, strict=True):
            K = intrinsics(name, cfg)
            cam = (np.linalg.inv(cam_to_ego(name)) @ pts.T).T
            front = cam[:, 2] > 0.5
            uv = (K @ cam[front, :3].T).T
            u, v = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
            ok = (u >= 0) & (u < cfg.image_width) & (v >= 0) & (v < cfg.image_height)
            ids = view.instance[v[ok].astype(int), u[ok].astype(int)]
            checked += int(ok.sum())
            agreed += int((ids == inst[front][ok]).sum())
    assert checked > 50
    assert agreed / checked > 0.8, f"only {agreed}/{checked} LiDAR points land on their vehicle's pixels"


def test_camera_calibration_is_nuscenes_like(tiny_config) -> None:
    front = cam_to_ego("CAM_FRONT")
    np.testing.assert_allclose(front[:3, 2], [1, 0, 0], atol=1e-9)  # z forward = ego x
    np.testing.assert_allclose(front[:3, 0], [0, -1, 0], atol=1e-9)  # x right = ego -y
    left = cam_to_ego("CAM_FRONT_LEFT")
    assert left[1, 2] > 0.8  # looks to the left
    K = intrinsics("CAM_FRONT", tiny_config.sensors)
    assert K[0, 2] == tiny_config.sensors.image_width / 2


def test_bev_labels_match_the_world(clean_world) -> None:
    t = clean_world.config.sensor_steps()[0]
    lab = clean_world.bev_label(t)
    grid = clean_world.config.bev_grid
    assert lab.shape == (len(BEVClass), grid.size, grid.size)
    pose = clean_world.ego_pose(t)
    centers = grid.cell_centers().reshape(-1, 2)
    drivable = clean_world.raster.drivable_at(pose.apply_points(centers)).reshape(grid.size, grid.size)
    agree = (lab[BEVClass.DRIVABLE] > 0) == drivable
    assert agree.mean() > 0.95
    row, col = (int(v) for v in grid.ego_to_cell(np.zeros(2)))
    assert lab[BEVClass.DRIVABLE, row, col] == 1  # the ego drives on the road
    assert lab[BEVClass.LANE_DIVIDER].sum() > 0
