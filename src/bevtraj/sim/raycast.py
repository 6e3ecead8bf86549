"""Vectorised ray casting against the ground (with raised sidewalks) and vertical boxes.

Rays are grouped in *columns* that share a horizontal direction (a LiDAR azimuth or a level
camera's pixel column); a ray is its column's azimuth plus a slope dz/dt, t being the horizontal
distance. Because every obstacle is a vertical prism, a box can only be hit by the columns inside
its angular extent, so the caster pairs boxes with those columns only and solves each pair in 2D,
then lifts the answer to every ray of the column at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from bevtraj.sim.raster import BASE_COLOR, CURB_HEIGHT_M, Material, WorldRaster
from bevtraj.sim.scenery import Boxes
from bevtraj.typing import NDArrayF

NO_INSTANCE = -(2**31)
"""Instance id of ground, curb and sky hits."""


@dataclass
class Hits:
    """What every ray hit; arrays are (C * R,) in column-major ray order (column, then row).

    Attributes:
        t: Horizontal distance to the hit (inf = nothing within range).
        point: (N, 3) world hit point.
        material: ``Material`` code (SKY for misses).
        instance: Box instance id, or ``NO_INSTANCE``.
        normal: (N, 3) surface normal.
        box: Index of the hit box in the given ``Boxes`` (-1 for ground / misses).
    """

    t: NDArrayF
    point: NDArrayF
    material: npt.NDArray[np.uint8]
    instance: npt.NDArray[np.int64]
    normal: NDArrayF
    box: npt.NDArray[np.int64]


def footprint_slab(
    loc_x: NDArrayF,
    loc_y: NDArrayF,
    cos_yaw: NDArrayF,
    sin_yaw: NDArrayF,
    dx: NDArrayF,
    dy: NDArrayF,
    half_x: NDArrayF,
    half_y: NDArrayF,
) -> tuple[NDArrayF, NDArrayF, NDArrayF, NDArrayF]:
    """2D slab test of horizontal rays against box footprints, one ray and one box per pair.

    Args:
        loc_x: (P,) ray origin x in the box frame (``loc_y``: y).
        loc_y: (P,) ray origin y in the box frame.
        cos_yaw: (P,) cosine of the box yaw (``sin_yaw``: sine).
        sin_yaw: (P,) sine of the box yaw.
        dx: (P,) world x of the unit ray direction (``dy``: y).
        dy: (P,) world y of the unit ray direction.
        half_x: (P,) half length of the box (``half_y``: half width).
        half_y: (P,) half width of the box.

    Returns:
        Entry and exit distances t_in, t_out (P,) (a hit where t_out > t_in > 0) and the entry
        face's normal (nx, ny) (P,) each in the box frame.
    """
    ddx = cos_yaw * dx + sin_yaw * dy
    ddy = -sin_yaw * dx + cos_yaw * dy
    ddx = np.where(np.abs(ddx) < 1e-12, 1e-12, ddx)
    ddy = np.where(np.abs(ddy) < 1e-12, 1e-12, ddy)
    tx1, tx2 = (-half_x - loc_x) / ddx, (half_x - loc_x) / ddx
    ty1, ty2 = (-half_y - loc_y) / ddy, (half_y - loc_y) / ddy
    txn, tyn = np.minimum(tx1, tx2), np.minimum(ty1, ty2)
    t_in = np.maximum(txn, tyn)
    t_out = np.minimum(np.maximum(tx1, tx2), np.maximum(ty1, ty2))
    x_axis = txn >= tyn
    sign = np.where(x_axis, -np.sign(ddx), -np.sign(ddy))
    return t_in, t_out, np.where(x_axis, sign, 0.0), np.where(x_axis, 0.0, sign)


def columns_for(
    lo: NDArrayF, hi: NDArrayF, az: NDArrayF, full_circle: bool
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """(box, column) pairs whose column azimuth lies in each box's [lo, hi] interval."""
    c = len(az)
    if full_circle:
        step = 2 * np.pi / c
        first = np.ceil((lo - az[0]) / step).astype(np.int64)
        last = np.floor((hi - az[0]) / step).astype(np.int64)
    else:
        mid = 0.5 * (az[0] + az[-1])
        rel = az - mid
        lo_rel = (lo - mid + np.pi) % (2 * np.pi) - np.pi
        hi_rel = lo_rel + (hi - lo)
        first = np.searchsorted(rel, lo_rel, side="left").astype(np.int64)
        last = np.searchsorted(rel, hi_rel, side="right").astype(np.int64) - 1
    count = np.maximum(last - first + 1, 0)
    if full_circle:
        count = np.minimum(count, c)
    box = np.repeat(np.arange(len(lo)), count)
    start = np.repeat(first - np.concatenate(([0], np.cumsum(count)[:-1])), count)
    col = start + np.arange(len(box))
    if full_circle:
        col = np.mod(col, c)
    return box, col


def cast(
    origin: NDArrayF,
    az: NDArrayF,
    slope: NDArrayF,
    boxes: Boxes,
    raster: WorldRaster,
    max_t: float,
    full_circle: bool,
) -> Hits:
    """Cast C x R rays from one origin.

    Args:
        origin: (3,) world position of the sensor.
        az: (C,) increasing world azimuths of the columns (uniform over 2 pi if ``full_circle``).
        slope: (C, R) dz per metre of horizontal travel of every ray.
        boxes: Obstacles.
        raster: Ground rasters.
        max_t: Largest horizontal distance considered.
        full_circle: Columns cover the full circle uniformly (LiDAR) rather than a camera's fan.

    Returns:
        The hits, ray (c, r) at flat index c * R + r.
    """
    n_col, n_row = slope.shape
    n = n_col * n_row
    ox, oy, oz = (float(v) for v in origin)
    dx, dy = np.cos(az), np.sin(az)
    k = slope.reshape(-1)
    best_t = np.full(n, np.inf)
    best_box = np.full(n, -1, dtype=np.int64)
    normal = np.zeros((n, 3))
    # Boxes: keep those within range and not containing the origin.
    rel = boxes.center - np.array([ox, oy])
    reach = np.linalg.norm(rel, axis=1) - np.linalg.norm(boxes.half, axis=1)
    cy_, sy_ = np.cos(boxes.yaw), np.sin(boxes.yaw)
    loc_x = -(cy_ * rel[:, 0] + sy_ * rel[:, 1])  # origin in box frame
    loc_y = -(-sy_ * rel[:, 0] + cy_ * rel[:, 1])
    inside = (np.abs(loc_x) < boxes.half[:, 0]) & (np.abs(loc_y) < boxes.half[:, 1])
    keep = np.flatnonzero((reach < max_t) & ~inside)
    if len(keep):
        corners = boxes.corners()[keep] - np.array([ox, oy])
        base = np.arctan2(rel[keep, 1], rel[keep, 0])
        ang = (np.arctan2(corners[..., 1], corners[..., 0]) - base[:, None] + np.pi) % (2 * np.pi) - np.pi
        lo, hi = base + ang.min(axis=1), base + ang.max(axis=1)
        pb, pc = columns_for(lo, hi, az, full_circle)
        b = keep[pb]
        t_in, t_out, nlx, nly = footprint_slab(
            loc_x[b], loc_y[b], cy_[b], sy_[b], dx[pc], dy[pc], boxes.half[b, 0], boxes.half[b, 1]
        )
        hit2d = (t_out > t_in) & (t_in > 0)
        pb, pc, b, t_in, t_out = pb[hit2d], pc[hit2d], b[hit2d], t_in[hit2d], t_out[hit2d]
        nlx, nly = nlx[hit2d], nly[hit2d]
        nwx = cy_[b] * nlx - sy_[b] * nly
        nwy = sy_[b] * nlx + cy_[b] * nly
        kk = slope[pc]  # (P, R)
        z0, z1 = boxes.z[b, 0][:, None], boxes.z[b, 1][:, None]
        z_in = oz + kk * t_in[:, None]
        side = (z_in >= z0) & (z_in <= z1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_top = (z1 - oz) / kk
            t_bot = (z0 - oz) / kk
        top = (z_in > z1) & (kk < 0) & (t_top <= t_out[:, None])
        bot = (z_in < z0) & (kk > 0) & (t_bot <= t_out[:, None])
        t_hit = np.where(side, t_in[:, None], np.where(top, t_top, np.where(bot, t_bot, np.inf)))
        ray = (pc[:, None] * n_row + np.arange(n_row)[None]).ravel()
        th = t_hit.ravel()
        ok = np.isfinite(th) & (th < max_t)
        ray, th = ray[ok], th[ok]
        pair = np.repeat(np.arange(len(pb)), n_row)[ok]
        kind = np.where(side, 0, np.where(top, 1, 2)).ravel()[ok]
        if len(ray):
            order = np.lexsort((th, ray))
            ray_o = ray[order]
            first = np.concatenate(([True], ray_o[1:] != ray_o[:-1]))
            sel = order[first]
            r_sel = ray[sel]
            best_t[r_sel] = th[sel]
            best_box[r_sel] = b[pair[sel]]
            kd = kind[sel]
            normal[r_sel, 0] = np.where(kd == 0, nwx[pair[sel]], 0.0)
            normal[r_sel, 1] = np.where(kd == 0, nwy[pair[sel]], 0.0)
            normal[r_sel, 2] = np.where(kd == 1, 1.0, np.where(kd == 2, -1.0, 0.0))
    # Ground plane and raised sidewalks.
    ray_dx = np.repeat(dx, n_row)
    ray_dy = np.repeat(dy, n_row)
    material = np.full(n, Material.SKY, dtype=np.uint8)
    down = k < 0
    with np.errstate(divide="ignore"):
        t_g = np.where(down, oz / np.where(down, -k, 1.0), np.inf)
        t_s = np.where(down, (oz - CURB_HEIGHT_M) / np.where(down, -k, 1.0), np.inf)
    t_g = np.minimum(t_g, max_t + 1)
    t_s = np.minimum(t_s, max_t + 1)
    gx, gy = ox + t_g * ray_dx, oy + t_g * ray_dy
    sx, sy = ox + t_s * ray_dx, oy + t_s * ray_dy
    mat_g = raster.material_at(np.stack((gx, gy), axis=-1))
    raised_s = raster.raised_at(np.stack((sx, sy), axis=-1))
    raised_g = mat_g == Material.SIDEWALK
    t_ground = np.where(down, t_g, np.inf)
    g_mat = mat_g.copy()
    g_normal_z = np.ones(n)
    t_ground = np.where(raised_s & down, t_s, t_ground)
    g_mat = np.where(raised_s & down, np.uint8(Material.SIDEWALK), g_mat)
    curb = raised_g & ~raised_s & down
    if curb.any():
        # The ray enters the curb between t_s and t_g: find the first raised sample.
        idx = np.flatnonzero(curb)
        fr = np.linspace(0, 1, 6)[None]
        tt = t_s[idx, None] + (t_g[idx, None] - t_s[idx, None]) * fr
        px, py = ox + tt * ray_dx[idx, None], oy + tt * ray_dy[idx, None]
        first_raised = raster.raised_at(np.stack((px, py), axis=-1)).argmax(axis=1)
        t_ground[idx] = tt[np.arange(len(idx)), first_raised]
        g_mat[idx] = Material.CURB
        g_normal_z[idx] = 0.0
    use_ground = (t_ground < best_t) & (t_ground <= max_t)
    t = np.where(use_ground, t_ground, best_t)
    box = np.where(use_ground, -1, best_box)
    hit_box = box >= 0
    material[use_ground] = g_mat[use_ground]
    material[hit_box] = boxes.material[box[hit_box]]
    instance = np.full(n, NO_INSTANCE, dtype=np.int64)
    instance[hit_box] = boxes.instance[box[hit_box]]
    normal[use_ground] = 0.0
    normal[use_ground, 2] = g_normal_z[use_ground]
    curb_hit = use_ground & (g_normal_z == 0)
    normal[curb_hit, 0], normal[curb_hit, 1] = -ray_dx[curb_hit], -ray_dy[curb_hit]
    finite = np.isfinite(t)
    tf = np.where(finite, t, 0.0)
    point = np.stack((ox + tf * ray_dx, oy + tf * ray_dy, oz + tf * k), axis=1)
    t = np.where(finite, t, np.inf)
    return Hits(t, point, material, instance, normal, box)


def ground_texture(raster: WorldRaster, xy: NDArrayF) -> NDArrayF:
    """Per-cell colour jitter (N,) in [-1, 1] from a hash of the raster cell (a stable texture)."""
    r, c, _ = raster.cells(xy)
    h = (r.astype(np.int64) * 73856093) ^ (c.astype(np.int64) * 19349663)
    return ((h % 1000) / 500.0 - 1.0).astype(np.float64)


def base_colors(hits: Hits, boxes: Boxes) -> NDArrayF:
    """(N, 3) unshaded colour of every hit."""
    col = BASE_COLOR[hits.material].astype(np.float64)
    hb = hits.box >= 0
    col[hb] = boxes.color[hits.box[hb]]
    return col
