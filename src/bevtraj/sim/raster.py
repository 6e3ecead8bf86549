"""World ground rasters (material and semantic labels) and the per-step BEV label raster.

The ground is a plane z = 0 with a material per raster cell; sidewalks are raised by
``CURB_HEIGHT_M``, as is the curb around a roundabout's central island. Label bits follow
``conventions.BEVClass`` (bit c = channel c).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, unique

import numpy as np
import numpy.typing as npt

from bevtraj.conventions import BEVClass
from bevtraj.geometry import SE2, BEVGrid, arc_length, left_normals
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.roads import (
    CROSSWALK_M,
    RING_SPLIT_M,
    Junction,
    RoadNetwork,
)
from bevtraj.typing import NDArrayF

CURB_HEIGHT_M = 0.15


@unique
class Material(IntEnum):
    """Surface materials; LiDAR intensity and camera colour come from these."""

    GRASS = 0
    ASPHALT = 1
    PAINT_WHITE = 2
    PAINT_YELLOW = 3
    SIDEWALK = 4
    CURB = 5
    BUILDING = 6
    WALL = 7
    VEGETATION = 8
    TRUNK = 9
    VEHICLE = 10
    PEDESTRIAN = 11
    CYCLIST = 12
    CONE = 13
    BARRIER = 14
    SKY = 15


NUM_MATERIALS = len(Material)
# LiDAR reflectivity on nuScenes' 0..255 scale: paint and cones are retro-reflective.
INTENSITY = np.array([6, 8, 60, 55, 20, 25, 22, 30, 10, 12, 35, 14, 30, 120, 90, 0], dtype=np.float32)
BASE_COLOR = np.array(
    [
        [72, 110, 52],
        [74, 74, 78],
        [225, 225, 220],
        [220, 180, 40],
        [150, 148, 142],
        [170, 168, 160],
        [160, 130, 110],
        [135, 120, 105],
        [50, 105, 45],
        [90, 65, 40],
        [120, 120, 130],
        [180, 80, 60],
        [60, 110, 190],
        [245, 120, 20],
        [230, 60, 40],
        [135, 175, 225],
    ],
    dtype=np.float32,
)


@dataclass
class WorldRaster:
    """Ground rasters over the world square ``[-half, half]^2``.

    Cell (r, c) covers x in [-half + c res, ...), y in [-half + r res, ...).

    Attributes:
        half: Half extent in metres.
        res: Cell size in metres.
        material: (N, N) uint8 ``Material`` codes.
        labels: (N, N) uint8 label bits (bit = ``BEVClass`` channel).
    """

    half: float
    res: float
    material: npt.NDArray[np.uint8]
    labels: npt.NDArray[np.uint8]

    @property
    def size(self) -> int:
        return int(self.material.shape[0])

    def cells(self, xy: NDArrayF) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.bool_]]:
        """Row, column (clipped) and an inside mask for world points (..., 2)."""
        c = np.floor((xy[..., 0] + self.half) / self.res).astype(np.intp)
        r = np.floor((xy[..., 1] + self.half) / self.res).astype(np.intp)
        inside = (c >= 0) & (c < self.size) & (r >= 0) & (r < self.size)
        return np.clip(r, 0, self.size - 1), np.clip(c, 0, self.size - 1), inside

    def material_at(self, xy: NDArrayF) -> npt.NDArray[np.uint8]:
        """Material (...) under world points (..., 2); grass outside the world."""
        r, c, inside = self.cells(xy)
        return np.where(inside, self.material[r, c], np.uint8(Material.GRASS)).astype(np.uint8)

    def label_bits_at(self, xy: NDArrayF) -> npt.NDArray[np.uint8]:
        r, c, inside = self.cells(xy)
        return np.where(inside, self.labels[r, c], np.uint8(0)).astype(np.uint8)

    def drivable_at(self, xy: NDArrayF) -> npt.NDArray[np.bool_]:
        return (self.label_bits_at(xy) & (1 << BEVClass.DRIVABLE)) > 0

    def raised_at(self, xy: NDArrayF) -> npt.NDArray[np.bool_]:
        m = self.material_at(xy)
        return (m == Material.SIDEWALK) | (m == Material.CURB)


class _Stamper:
    """Writes values into raster cells under points sampled in an arm's (sigma, d) coordinates."""

    def __init__(self, raster: WorldRaster) -> None:
        self.r = raster

    def points(self, xy: NDArrayF, s_lo: float, s_hi: float, d_lo: float, d_hi: float) -> NDArrayF:
        """World points (P, 2) and their (sigma, d) (P, 2) covering the band of a polyline."""
        step = self.r.res * 0.7
        sig = arc_length(xy)
        s = np.arange(max(s_lo, 0.0), min(s_hi, sig[-1]) + 1e-9, step)
        d = np.arange(d_lo, d_hi + 1e-9, step)
        if len(s) == 0 or len(d) == 0:
            return np.zeros((0, 4))
        normal = left_normals(xy)
        cx, cy = np.interp(s, sig, xy[:, 0]), np.interp(s, sig, xy[:, 1])
        nx, ny = np.interp(s, sig, normal[:, 0]), np.interp(s, sig, normal[:, 1])
        px = cx[:, None] + d[None] * nx[:, None]
        py = cy[:, None] + d[None] * ny[:, None]
        ss, dd = np.meshgrid(s, d, indexing="ij")
        return np.stack((px.ravel(), py.ravel(), ss.ravel(), dd.ravel()), axis=1)

    def put(self, arr: npt.NDArray[np.uint8], pts: NDArrayF, value: int, bit: bool = False) -> None:
        r, c, inside = self.r.cells(pts[:, :2])
        r, c = r[inside], c[inside]
        if bit:
            arr[r, c] |= np.uint8(value)
        else:
            arr[r, c] = np.uint8(value)


def build_raster(net: RoadNetwork, cfg: WorldConfig) -> WorldRaster:
    """Rasterise drivable area, sidewalks, lane paint and crosswalks of ``net``.

    Args:
        net: The road network.
        cfg: World configuration (extent, resolution, sidewalk width).

    Returns:
        The world rasters.
    """
    half = cfg.world_half_m
    size = int(np.ceil(2 * half / cfg.raster_res_m))
    raster = WorldRaster(
        half, cfg.raster_res_m, np.zeros((size, size), np.uint8), np.zeros((size, size), np.uint8)
    )
    st = _Stamper(raster)
    mat, lab = raster.material, raster.labels
    rh, sw, w, n = net.road_half, cfg.sidewalk_width_m, net.lane_width, net.lanes_per_direction
    drive_bit, div_bit = 1 << BEVClass.DRIVABLE, 1 << BEVClass.LANE_DIVIDER
    cross_bit, walk_bit = 1 << BEVClass.CROSSWALK, 1 << BEVClass.WALKWAY
    # Sidewalks first (asphalt overwrites them where roads meet).
    for arm in net.arms:
        for side in (-1, 1):
            lo, hi = (rh, rh + sw) if side > 0 else (-rh - sw, -rh)
            st.put(mat, st.points(arm.xy, 0, 1e9, lo, hi), Material.SIDEWALK)
    for j in net.junctions:
        r0, c0, _ = raster.cells(j.center - j.radius - sw - 1)
        r1, c1, _ = raster.cells(j.center + j.radius + sw + 1)
        win = (slice(r0, r1 + 1), slice(c0, c1 + 1))
        yy, xx = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
        px = -half + (xx + 0.5) * raster.res - j.center[0]
        py = -half + (yy + 0.5) * raster.res - j.center[1]
        dist = np.hypot(px, py)
        ring = (dist < j.radius + sw) & (mat[win] == Material.GRASS)
        mat[win][ring] = Material.SIDEWALK
        disk = dist < j.radius
        if j.is_roundabout:  # only the ring carriageway; the entry / exit arcs are stamped below
            disk &= np.abs(dist - j.ring_radius) < j.ring_width / 2
        mat[win][disk] = Material.ASPHALT
        lab[win][disk] |= np.uint8(drive_bit)
    for arm in net.arms:
        pts = st.points(arm.xy, 0, 1e9, -rh, rh)
        st.put(mat, pts, Material.ASPHALT)
        st.put(lab, pts, drive_bit, bit=True)
    for ln in net.lanes:
        if ln.kind == "connector":
            # Roundabout arcs are tight right turns: room for a truck's off-tracking on their outside (left).
            ring_arc = ln.turn in ("entry", "exit")
            pts = st.points(ln.xy, 0, 1e9, -w / 2 - 0.4, w / 2 + (1.4 if ring_arc else 0.4))
            st.put(mat, pts, Material.ASPHALT)
            st.put(lab, pts, drive_bit, bit=True)
    # Close single-cell holes the point stamping can leave on tight curves.
    drive = (lab & drive_bit) > 0
    hole = np.zeros_like(drive)
    hole[1:-1, 1:-1] = ~drive[1:-1, 1:-1] & (
        drive[:-2, 1:-1].astype(np.int8) + drive[2:, 1:-1] + drive[1:-1, :-2] + drive[1:-1, 2:] >= 3
    )
    lab[hole] |= np.uint8(drive_bit)
    mat[hole] = Material.ASPHALT
    mat[(mat == Material.SIDEWALK) & ((lab & drive_bit) > 0)] = Material.ASPHALT
    walk = mat == Material.SIDEWALK
    lab[walk] |= np.uint8(walk_bit)
    for j in net.junctions:
        if j.is_roundabout:
            _paint_ring(raster, net, j)
    # Lane paint along arms, kept out of the junctions and crosswalks.
    for arm in net.arms:
        length = arc_length(arm.xy)[-1]
        s0 = CROSSWALK_M[1] + 0.5 if arm.start_junction >= 0 else 0.0
        s1 = length - (CROSSWALK_M[1] + 0.5 if arm.end_junction >= 0 else 0.0)
        yellow = st.points(arm.xy, s0, s1, -0.12, 0.12)
        st.put(mat, yellow, Material.PAINT_YELLOW)
        st.put(lab, st.points(arm.xy, s0, s1, -0.2, 0.2), div_bit, bit=True)
        for side in (-1, 1):
            edge = st.points(arm.xy, s0, s1, side * n * w - 0.08, side * n * w + 0.08)
            st.put(mat, edge, Material.PAINT_WHITE)
            if n == 2:
                dash = st.points(arm.xy, s0, s1, side * w - 0.08, side * w + 0.08)
                dash = dash[np.mod(dash[:, 2], 9.0) < 3.0]
                st.put(mat, dash, Material.PAINT_WHITE)
                st.put(lab, st.points(arm.xy, s0, s1, side * w - 0.2, side * w + 0.2), div_bit, bit=True)
        # Stop lines across the lanes that enter a junction; a dashed yield line where a lane
        # meets a roundabout (vehicles wait there for a gap in the ring).
        if arm.end_junction >= 0:
            st.put(mat, st.points(arm.xy, s1 - 0.4, s1, -n * w, 0), Material.PAINT_WHITE)
        if arm.start_junction >= 0 and net.junctions[arm.start_junction].is_roundabout:
            yield_line = st.points(arm.xy, 0.1, 0.5, RING_SPLIT_M + 0.2, RING_SPLIT_M + n * w - 0.2)
            st.put(mat, yield_line[np.mod(yield_line[:, 3], 0.8) < 0.45], Material.PAINT_WHITE)
        elif arm.start_junction >= 0:
            st.put(mat, st.points(arm.xy, s0, s0 + 0.4, 0, n * w), Material.PAINT_WHITE)
        for at_start, jn in ((True, arm.start_junction), (False, arm.end_junction)):
            if jn < 0:
                continue
            lo, hi = CROSSWALK_M if at_start else (length - CROSSWALK_M[1], length - CROSSWALK_M[0])
            band = st.points(arm.xy, lo, hi, -rh + 0.3, rh - 0.3)
            st.put(lab, band, cross_bit, bit=True)
            zebra = band[np.mod(band[:, 3], 1.2) < 0.6]
            st.put(mat, zebra, Material.PAINT_WHITE)
    return raster


def _paint_ring(raster: WorldRaster, net: RoadNetwork, j: Junction) -> None:
    """The central island of roundabout ``j`` (grass inside a raised curb, never drivable) and the
    ring's edge lines (the outer one broken where the entry and exit arcs meet the ring)."""
    mat, lab = raster.material, raster.labels
    inner = j.ring_radius - j.ring_width / 2
    outer = j.ring_radius + j.ring_width / 2
    r0, c0, _ = raster.cells(j.center - outer - 1)
    r1, c1, _ = raster.cells(j.center + outer + 1)
    win = (slice(r0, r1 + 1), slice(c0, c1 + 1))
    yy, xx = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
    px = -raster.half + (xx + 0.5) * raster.res
    py = -raster.half + (yy + 0.5) * raster.res
    dist = np.hypot(px - j.center[0], py - j.center[1])
    island = dist < inner
    mat[win][island] = Material.GRASS
    mat[win][island & (dist > inner - 0.35)] = Material.CURB
    lab[win][island] = np.uint8(0)
    mat[win][(dist > inner + 0.25) & (dist < inner + 0.4)] = Material.PAINT_WHITE
    edge = (dist > outer - 0.4) & (dist < outer - 0.25)
    arcs = np.concatenate([ln.xy for ln in net.lanes if ln.kind == "connector" and ln.junction >= 0])
    if edge.any() and len(arcs):
        pts = np.stack((px[edge], py[edge]), axis=1)
        near = np.zeros(len(pts), dtype=bool)
        for chunk in np.array_split(np.arange(len(arcs)), max(len(arcs) // 64, 1)):
            gap = np.linalg.norm(pts[:, None] - arcs[chunk][None], axis=-1).min(axis=1)
            near |= gap < net.lane_width / 2 + 1.6
        keep = np.zeros_like(edge)
        keep[edge] = ~near
        mat[win][keep] = Material.PAINT_WHITE


def bev_labels(raster: WorldRaster, ego_pose: SE2, grid: BEVGrid) -> npt.NDArray[np.uint8]:
    """The BEV semantic raster of one step in that step's ego frame.

    Each BEV cell is sampled at sub-cell points: area classes (drivable, crosswalk, walkway) take
    the majority, thin lane dividers any hit, so 0.2 m paint survives in 0.8 m cells.

    Args:
        raster: World rasters.
        ego_pose: Ego pose in the world (ego -> world).
        grid: The BEV grid layout.

    Returns:
        (len(BEVClass), H, W) uint8 in {0, 1}.
    """
    k = int(np.clip(np.ceil(grid.cell_m / raster.res), 1, 3))
    centers = grid.cell_centers()  # (H, W, 2) ego frame
    off = ((np.arange(k) + 0.5) / k - 0.5) * grid.cell_m
    ox, oy = np.meshgrid(off, off, indexing="ij")
    sub = centers[:, :, None, :] + np.stack((ox.ravel(), oy.ravel()), axis=1)[None, None]
    world = ego_pose.apply_points(sub)
    bits = raster.label_bits_at(world)  # (H, W, k*k)
    out = np.zeros((len(BEVClass), grid.size, grid.size), np.uint8)
    for c in BEVClass:
        hit = (bits & (1 << c)) > 0
        out[c] = hit.any(axis=-1) if c == BEVClass.LANE_DIVIDER else (hit.mean(axis=-1) >= 0.5)
    return out
