"""The preview of one embedded-world scene (``bevtraj sim preview``): the BEV of a step (label
raster, LiDAR by intensity, past and future tracks) beside the six cameras. matplotlib is imported on
first use.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def draw_preview(world: object, t: int, out: Path) -> None:
    """BEV of step ``t`` (labels, LiDAR by intensity, past and future tracks) beside the 6 cameras."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bevtraj.conventions import CAMERA_NAMES, FUTURE_STEPS, PAST_STEPS, AgentType
    from bevtraj.geometry import box_corners
    from bevtraj.sim.world import World

    assert isinstance(world, World)
    cfg = world.config
    grid = cfg.bev_grid
    labels = world.bev_label(t)
    rgb = np.full((grid.size, grid.size, 3), 0.12)
    rgb[labels[0] > 0] = (0.32, 0.32, 0.36)
    rgb[labels[3] > 0] = (0.25, 0.45, 0.3)
    rgb[labels[2] > 0] = (0.55, 0.5, 0.3)
    rgb[labels[1] > 0] = (0.85, 0.85, 0.5)
    lidar, _ = world.render_lidar(t)
    cams = world.render_cameras(t)
    fig = plt.figure(figsize=(16, 7.5))
    ax = fig.add_axes((0.01, 0.04, 0.45, 0.9))
    r = grid.range_m
    ax.imshow(rgb, extent=(r, -r, -r, r))  # horizontal axis: y (left is +y), vertical: x (forward up)
    near = (np.abs(lidar[:, 0]) < r) & (np.abs(lidar[:, 1]) < r)
    pts = lidar[near]
    ax.scatter(pts[:, 1], pts[:, 0], s=0.3, c=np.clip(pts[:, 3] / 80.0, 0, 1), cmap="autumn", lw=0)
    tr = world.tracks
    inv = world.ego_pose(t).inverse()
    colors = {AgentType.VEHICLE: "c", AgentType.PEDESTRIAN: "m", AgentType.CYCLIST: "y"}
    for a in np.flatnonzero(tr.valid[:, t]):
        lo, hi = max(t - PAST_STEPS + 1, 0), min(t + FUTURE_STEPS, cfg.num_steps - 1)
        past = np.arange(lo, t + 1)
        fut = np.arange(t, hi + 1)
        past, fut = past[tr.valid[a, past]], fut[tr.valid[a, fut]]
        p = inv.apply_points(tr.positions[a, past])
        f = inv.apply_points(tr.positions[a, fut])
        col = "w" if a == tr.ego else colors.get(AgentType(int(tr.types[a])), "c")
        ax.plot(p[:, 1], p[:, 0], color=col, lw=1.2)
        ax.plot(f[:, 1], f[:, 0], color=col, lw=0.8, ls="--")
        corners = box_corners(tr.positions[a, t], tr.headings[a, t], tr.sizes[a, 0] / 2, tr.sizes[a, 1] / 2)
        c = inv.apply_points(corners)
        ax.fill(c[:, 1], c[:, 0], color=col, alpha=0.6 if not tr.parked[a] else 0.3)
    ax.set_xlim(r, -r)
    ax.set_ylim(-r, r)
    ax.set_title(
        f"seed {world.seed} | {world.network.layout} | step {t} | {', '.join(sorted(world.tags)) or 'clear'}"
    )
    ax.set_xticks([])
    ax.set_yticks([])
    order = ["CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"]
    for k, name in enumerate(order):
        view = cams[CAMERA_NAMES.index(name)]
        axc = fig.add_axes((0.48 + (k % 3) * 0.173, 0.52 - (k // 3) * 0.42, 0.168, 0.4))
        axc.imshow(view.image)
        axc.set_title(name, fontsize=8)
        axc.axis("off")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
