"""Static world objects set back from the road: buildings, walls, trees, hedges, parked cars and
construction zones (cones and barriers closing a lane). Every object is a yaw-aligned box."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from bevtraj.conventions import BEVClass
from bevtraj.geometry import arc_length, box_corners, tangent_headings
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.raster import Material, WorldRaster
from bevtraj.sim.roads import Junction, RoadNetwork
from bevtraj.typing import NDArrayF


@dataclass
class Boxes:
    """Vertical boxes (prisms) for ray casting.

    Attributes:
        center: (B, 2) world x, y of the footprint centre.
        yaw: (B,) heading of the box's length axis.
        half: (B, 2) half length, half width.
        z: (B, 2) bottom and top heights.
        material: (B,) ``Material`` codes.
        instance: (B,) int64 object id: agent row (>= 0) for agents, negative for static objects.
        color: (B, 3) float32 RGB base colour.
    """

    center: NDArrayF
    yaw: NDArrayF
    half: NDArrayF
    z: NDArrayF
    material: npt.NDArray[np.uint8]
    instance: npt.NDArray[np.int64]
    color: npt.NDArray[np.float32]

    @staticmethod
    def empty() -> Boxes:
        return Boxes(
            np.zeros((0, 2)),
            np.zeros(0),
            np.zeros((0, 2)),
            np.zeros((0, 2)),
            np.zeros(0, np.uint8),
            np.zeros(0, np.int64),
            np.zeros((0, 3), np.float32),
        )

    def __len__(self) -> int:
        return len(self.yaw)

    @staticmethod
    def concat(parts: list[Boxes]) -> Boxes:
        parts = [p for p in parts if len(p)] or [Boxes.empty()]
        return Boxes(
            np.concatenate([p.center for p in parts]),
            np.concatenate([p.yaw for p in parts]),
            np.concatenate([p.half for p in parts]),
            np.concatenate([p.z for p in parts]),
            np.concatenate([p.material for p in parts]),
            np.concatenate([p.instance for p in parts]),
            np.concatenate([p.color for p in parts]),
        )

    def select(self, mask: npt.NDArray[np.bool_]) -> Boxes:
        return Boxes(
            self.center[mask],
            self.yaw[mask],
            self.half[mask],
            self.z[mask],
            self.material[mask],
            self.instance[mask],
            self.color[mask],
        )

    def corners(self) -> NDArrayF:
        """Footprint corners (B, 4, 2)."""
        return box_corners(self.center, self.yaw, self.half[:, 0], self.half[:, 1])


@dataclass
class _BoxList:
    rows: list[tuple[float, ...]] = field(default_factory=list)

    def add(
        self,
        x: float,
        y: float,
        yaw: float,
        hl: float,
        hw: float,
        z0: float,
        z1: float,
        material: int,
        instance: int,
        color: NDArrayF,
    ) -> None:
        self.rows.append((x, y, yaw, hl, hw, z0, z1, material, instance, *color))

    def boxes(self) -> Boxes:
        if not self.rows:
            return Boxes.empty()
        a = np.asarray(self.rows, dtype=np.float64)
        return Boxes(
            a[:, 0:2],
            a[:, 2],
            a[:, 3:5],
            a[:, 5:7],
            a[:, 7].astype(np.uint8),
            a[:, 8].astype(np.int64),
            a[:, 9:12].astype(np.float32),
        )


@dataclass
class Closure:
    """A construction zone closing ``lane`` between lane arc lengths ``s0`` and ``s1``."""

    lane: int
    s0: float
    s1: float


@dataclass
class Scenery:
    """Static objects of a scene.

    Attributes:
        boxes: Buildings, walls, vegetation, cones, barriers (instances negative).
        parked: (Q, 5) parked cars: x, y, yaw, length, width.
        closures: Lanes closed by construction.
        construction: Whether the scene has a construction zone.
    """

    boxes: Boxes
    parked: NDArrayF
    closures: list[Closure]
    construction: bool


class _Occupancy:
    """A 1 m grid of taken ground (roads, sidewalks, placed objects)."""

    def __init__(self, raster: WorldRaster) -> None:
        k = max(round(1.0 / raster.res), 1)
        n = raster.size // k
        keep = (1 << BEVClass.DRIVABLE) | (1 << BEVClass.WALKWAY)
        taken = (raster.labels[: n * k, : n * k] & keep) > 0
        self.taken: npt.NDArray[np.bool_] = np.asarray(taken.reshape(n, k, n, k).any(axis=(1, 3)))
        self.cell = k * raster.res
        self.half = raster.half
        self.n = n

    def _cells(self, corners: NDArrayF) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]] | None:
        o, a, b = corners[0], corners[1] - corners[0], corners[3] - corners[0]
        na = max(int(np.linalg.norm(a) / 0.5), 1) + 1
        nb = max(int(np.linalg.norm(b) / 0.5), 1) + 1
        u, v = np.meshgrid(np.linspace(0, 1, na), np.linspace(0, 1, nb), indexing="ij")
        p = o + u.reshape(-1, 1) * a + v.reshape(-1, 1) * b
        c = np.floor((p[:, 0] + self.half) / self.cell).astype(np.intp)
        r = np.floor((p[:, 1] + self.half) / self.cell).astype(np.intp)
        if c.min() < 0 or r.min() < 0 or c.max() >= self.n or r.max() >= self.n:
            return None
        return r, c

    def try_take(self, x: float, y: float, yaw: float, hl: float, hw: float, margin: float = 0.6) -> bool:
        cells = self._cells(box_corners(np.array([x, y]), yaw, hl + margin, hw + margin))
        if cells is None or self.taken[cells].any():
            return False
        self.taken[cells] = True
        return True


def _frame(arm_xy: NDArrayF, sigma: float) -> tuple[NDArrayF, NDArrayF, float]:
    s = arc_length(arm_xy)
    h = np.unwrap(tangent_headings(arm_xy))
    p = np.array([np.interp(sigma, s, arm_xy[:, 0]), np.interp(sigma, s, arm_xy[:, 1])])
    yaw = float(np.interp(sigma, s, h))
    return p, np.array([-np.sin(yaw), np.cos(yaw)]), yaw


def build_scenery(
    net: RoadNetwork, raster: WorldRaster, cfg: WorldConfig, rng: np.random.Generator, construction: bool
) -> Scenery:
    """Place static objects beside the roads.

    Args:
        net: Road network.
        raster: World rasters (to keep objects off roads and sidewalks).
        cfg: World configuration.
        rng: The scene's scenery generator.
        construction: Whether to build a construction zone.

    Returns:
        The scenery.
    """
    occ = _Occupancy(raster)
    out = _BoxList()
    inst = -1
    rh, sw, w, n = net.road_half, cfg.sidewalk_width_m, net.lane_width, net.lanes_per_direction
    half_world = cfg.world_half_m
    for jn in net.junctions:
        if jn.is_roundabout:
            inst = _island(out, occ, jn, rng, inst)
    closures: list[Closure] = []
    cone_zone: list[tuple[int, bool, float, float]] = []  # arm, forward side, sigma range
    if construction:
        lanes = [ln for ln in net.lanes if ln.kind == "arm" and ln.index == n - 1 and ln.length > 80]
        # A closure starts right after a junction, so no vehicle is ever caught inside it.
        starting = [
            ln
            for ln in lanes
            if (net.arms[ln.arm].start_junction if ln.forward else net.arms[ln.arm].end_junction) >= 0
        ]
        pool = starting or lanes
        if pool:
            ln = pool[int(rng.integers(len(pool)))]
            closes = n == 2 and bool(starting)
            s0 = 12.0 if starting else float(rng.uniform(20, ln.length - 60))
            s1 = s0 + float(rng.uniform(25, 40))
            sig0, sig1 = sorted((float(np.interp(s0, ln.s, ln.sigma)), float(np.interp(s1, ln.s, ln.sigma))))
            side = -1.0 if ln.forward else 1.0
            cone_zone.append((ln.arm, ln.forward, sig0, sig1))
            arm_xy = net.arms[ln.arm].xy
            if closes:
                closures.append(Closure(ln.id, s0, s1))
                d_line = side * (w + 0.25)
            else:
                d_line = side * (n * w + 0.3)
            for sg in np.arange(sig0, sig1, 2.5):
                p, nrm, yaw = _frame(arm_xy, float(sg))
                q = p + d_line * nrm
                out.add(q[0], q[1], yaw, 0.18, 0.18, 0.0, 0.7, Material.CONE, inst, _color(Material.CONE))
                inst -= 1
            start = sig0 if ln.forward else sig1
            for k in range(3):
                p, nrm, yaw = _frame(arm_xy, start)
                lat = (n * w - w / 2 + (k - 1) * 0.9) if closes else (n * w + 0.6 + k * 0.6)
                q = p + side * lat * nrm
                out.add(
                    q[0],
                    q[1],
                    yaw + np.pi / 2,
                    0.45,
                    0.2,
                    0.0,
                    1.0,
                    Material.BARRIER,
                    inst,
                    _color(Material.BARRIER),
                )
                inst -= 1
    # Parked cars along the parking strips, away from junctions and construction.
    parked: list[tuple[float, float, float, float, float]] = []
    want = int(rng.integers(cfg.num_parked[0], cfg.num_parked[1] + 1))
    slots = []
    for a, arm in enumerate(net.arms):
        length = arc_length(arm.xy)[-1]
        for forward in (True, False):
            for sg in np.arange(22.0, length - 22.0, 6.5):
                if any(z[0] == a and z[1] == forward and z[2] - 8 < sg < z[3] + 8 for z in cone_zone):
                    continue
                p, nrm, yaw = _frame(arm.xy, float(sg))
                q = p + (-1.0 if forward else 1.0) * (n * w + 1.2) * nrm
                if max(abs(q[0]), abs(q[1])) < cfg.map_size_m / 2 + cfg.margin_m / 2:
                    slots.append((q[0], q[1], yaw if forward else yaw + np.pi))
    if slots and want:
        order = rng.permutation(len(slots))[:want]
        for i in np.sort(order):
            x, y, yaw = slots[int(i)]
            length, width = float(rng.uniform(4.0, 5.0)), float(rng.uniform(1.75, 1.95))
            # Not geometry.wrap_angle: it differs in the last bit (worlds must not change).
            parked.append((x, y, float(np.arctan2(np.sin(yaw), np.cos(yaw))), length, width))
    # Roadside: buildings, walls, trees and hedges.
    for arm in net.arms:
        length = float(arc_length(arm.xy)[-1])
        for side in (-1.0, 1.0):
            sg = float(rng.uniform(0, 6))
            while sg < length:
                kind = rng.choice(4, p=[0.5, 0.25, 0.13, 0.12])
                span = float(rng.uniform(8, 24))
                mid = sg + span / 2
                p, nrm, yaw = _frame(arm.xy, min(mid, length))
                if max(abs(p[0]), abs(p[1])) > half_world:
                    sg += span
                    continue
                if kind == 0:
                    depth = float(rng.uniform(8, 18))
                    off = rh + sw + float(rng.uniform(1.5, 7)) + depth / 2
                    q = p + side * off * nrm
                    if occ.try_take(q[0], q[1], yaw, span / 2, depth / 2):
                        height = float(rng.uniform(4, 10) if rng.random() < 0.7 else rng.uniform(10, 24))
                        out.add(
                            q[0],
                            q[1],
                            yaw,
                            span / 2,
                            depth / 2,
                            0.0,
                            height,
                            Material.BUILDING,
                            inst,
                            _color(Material.BUILDING, rng),
                        )
                        inst -= 1
                elif kind == 1:
                    for t in np.arange(sg + 2, sg + span, float(rng.uniform(5, 8))):
                        p2, nrm2, _yaw2 = _frame(arm.xy, float(min(t, length)))
                        q = p2 + side * (rh + sw + float(rng.uniform(1.5, 4))) * nrm2
                        r = float(rng.uniform(1.3, 2.3))
                        if occ.try_take(q[0], q[1], 0.0, r, r, margin=0.2):
                            top = float(rng.uniform(4.5, 8))
                            out.add(
                                q[0],
                                q[1],
                                0.0,
                                0.2,
                                0.2,
                                0.0,
                                2.4,
                                Material.TRUNK,
                                inst,
                                _color(Material.TRUNK, rng),
                            )
                            out.add(
                                q[0],
                                q[1],
                                float(rng.uniform(0, np.pi)),
                                r,
                                r,
                                2.4,
                                top,
                                Material.VEGETATION,
                                inst,
                                _color(Material.VEGETATION, rng),
                            )
                            inst -= 1
                elif kind == 2:
                    q = p + side * (rh + sw + 0.6) * nrm
                    if occ.try_take(q[0], q[1], yaw, span / 2, 0.15, margin=0.3):
                        out.add(
                            q[0],
                            q[1],
                            yaw,
                            span / 2,
                            0.15,
                            0.0,
                            float(rng.uniform(1.8, 3.0)),
                            Material.WALL,
                            inst,
                            _color(Material.WALL, rng),
                        )
                        inst -= 1
                else:
                    q = p + side * (rh + sw + 0.9) * nrm
                    if occ.try_take(q[0], q[1], yaw, span / 2, 0.5, margin=0.3):
                        out.add(
                            q[0],
                            q[1],
                            yaw,
                            span / 2,
                            0.5,
                            0.0,
                            float(rng.uniform(0.9, 1.6)),
                            Material.VEGETATION,
                            inst,
                            _color(Material.VEGETATION, rng),
                        )
                        inst -= 1
                sg += span + float(rng.uniform(1, 8))
    return Scenery(
        out.boxes(), np.asarray(parked, dtype=np.float64).reshape(-1, 5), closures, bool(cone_zone)
    )


def _island(out: _BoxList, occ: _Occupancy, jn: Junction, rng: np.random.Generator, inst: int) -> int:
    """Trees and bushes on a roundabout's central island, kept (crowns too) inside its curb.

    Returns:
        The next free (negative) instance id.
    """
    inner = jn.ring_radius - jn.ring_width / 2 - 0.8
    for _ in range(int(rng.integers(2, 6))):
        r = float(rng.uniform(1.2, min(2.3, inner / 2)))
        ang, rad = float(rng.uniform(-np.pi, np.pi)), float(rng.uniform(0, inner - r))
        q = jn.center + rad * np.array([np.cos(ang), np.sin(ang)])
        if not occ.try_take(q[0], q[1], 0.0, r, r, margin=0.2):
            continue
        if rng.random() < 0.6:
            top = float(rng.uniform(4.5, 8))
            out.add(q[0], q[1], 0.0, 0.2, 0.2, 0.0, 2.4, Material.TRUNK, inst, _color(Material.TRUNK, rng))
            z0 = 2.4
        else:
            top, z0 = float(rng.uniform(0.8, 1.6)), 0.0
        yaw = float(rng.uniform(0, np.pi))
        # A square crown's corners reach r * sqrt(2) from q: shrink it to stay within r.
        h = r / np.sqrt(2)
        out.add(q[0], q[1], yaw, h, h, z0, top, Material.VEGETATION, inst, _color(Material.VEGETATION, rng))
        inst -= 1
    return inst


def _color(material: int, rng: np.random.Generator | None = None) -> NDArrayF:
    from bevtraj.sim.raster import BASE_COLOR

    base = BASE_COLOR[material].astype(np.float64)
    if rng is None:
        return base
    return np.clip(base * rng.uniform(0.75, 1.25, size=3), 0, 255)
