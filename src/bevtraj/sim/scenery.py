"""Static world objects set back from the road: buildings, walls, trees, hedges, parked cars and
construction zones (cones and barriers closing a lane). Every object is a yaw-aligned box."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from bevtraj.conventions import AgentType, BEVClass
from bevtraj.geometry import arc_length, box_corners, tangent_headings, wrap_angle
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.parameters import (
    BARRIER_GAP_M,
    BARRIER_SIZE_M,
    CONE_SIZE_M,
    CONE_SPACING_M,
    P_BARRIER_ROW,
    PARKED_CLASSES,
    PARKED_GAP_M,
    PARKED_ROW_REACH_M,
    PARKED_ROW_SLOTS,
    PARKING_SLOT_M,
    ROADWORK_LENGTH_M,
)
from bevtraj.sim.raster import Material, WorldRaster
from bevtraj.sim.roads import Junction, RoadNetwork
from bevtraj.typing import NDArrayF

Range = tuple[float, float]
"""A (min, max) pair."""


def draw_size(
    rng: np.random.Generator, length: Range, width: Range, height: Range
) -> tuple[float, float, float]:
    """A box's (length, width, height), each drawn uniformly from its range, in that order."""
    return float(rng.uniform(*length)), float(rng.uniform(*width)), float(rng.uniform(*height))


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
class StaticAgents:
    """Static objects that are agents of the scene (never moving, valid all scene): rows of parked
    vehicles and two-wheelers, cones and barriers.

    Attributes:
        xy: (N, 2) footprint centres.
        yaw: (N,) headings of the length axes.
        size: (N, 3) length, width, height.
        kind: (N,) int64 ``AgentType`` codes.
        material: (N,) ``Material`` codes (how sensors see them).
    """

    xy: NDArrayF
    yaw: NDArrayF
    size: NDArrayF
    kind: npt.NDArray[np.int64]
    material: npt.NDArray[np.uint8]

    @staticmethod
    def empty() -> StaticAgents:
        return StaticAgents(
            np.zeros((0, 2)), np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.uint8)
        )

    def __len__(self) -> int:
        return len(self.yaw)


@dataclass
class Scenery:
    """Static objects of a scene.

    Attributes:
        boxes: Buildings, walls, vegetation (instances negative).
        parked: (Q, 5) parked cars scattered along the curbs: x, y, yaw, length, width.
        closures: Lanes closed by construction.
        construction: Whether the scene has a construction zone.
        statics: Static agents: parked rows, two-wheelers, the cones and barriers of construction
            and of kerbside road works (see ``StaticAgents``).
    """

    boxes: Boxes
    parked: NDArrayF
    closures: list[Closure]
    construction: bool
    statics: StaticAgents = field(default_factory=StaticAgents.empty)


class _Placed:
    """Footprints of the objects placed in the parking strips and lanes, so that no two overlap."""

    def __init__(self) -> None:
        self.corners: list[NDArrayF] = []
        self.center: list[NDArrayF] = []
        self.radius: list[float] = []
        self.rows: list[tuple[float, ...]] = []  # x, y, yaw, length, width, height, kind, material

    def free(self, x: float, y: float, yaw: float, length: float, width: float, gap: float = 0.0) -> bool:
        """Whether a box (grown by ``gap`` / 2 on every side) touches no placed footprint."""
        if not self.center:
            return True
        hl, hw = length / 2 + gap / 2, width / 2 + gap / 2
        c = box_corners(np.array([x, y]), yaw, hl, hw)
        d = np.linalg.norm(np.asarray(self.center) - np.array([x, y]), axis=1)
        near = np.flatnonzero(d < np.asarray(self.radius) + np.hypot(hl, hw))
        return not any(_touch(c, self.corners[i]) for i in near)

    def take(self, x: float, y: float, yaw: float, length: float, width: float) -> None:
        """Mark a footprint as taken (not an agent: a scattered parked car)."""
        self.corners.append(box_corners(np.array([x, y]), yaw, length / 2, width / 2))
        self.center.append(np.array([x, y]))
        self.radius.append(float(np.hypot(length, width) / 2))

    def add(
        self, x: float, y: float, yaw: float, size: tuple[float, float, float], kind: int, mat: int
    ) -> None:
        """A static agent of ``size`` (length, width, height), ``kind`` (AgentType), ``mat`` (Material)."""
        self.take(x, y, yaw, size[0], size[1])
        self.rows.append((x, y, yaw, *size, kind, mat))

    def agents(self) -> StaticAgents:
        if not self.rows:
            return StaticAgents.empty()
        a = np.asarray(self.rows, dtype=np.float64)
        return StaticAgents(a[:, 0:2], a[:, 2], a[:, 3:6], a[:, 6].astype(np.int64), a[:, 7].astype(np.uint8))


def _touch(a: NDArrayF, b: NDArrayF) -> bool:
    """Separating-axis test of two footprints (4, 2): True where they intersect (touching counts)."""
    for box in (a, b):
        for k in (0, 1):
            edge = box[k + 1] - box[k]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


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


_FRAMES: dict[bytes, tuple[NDArrayF, NDArrayF]] = {}


def _frame(arm_xy: NDArrayF, sigma: float) -> tuple[NDArrayF, NDArrayF, float]:
    """Point, left normal and heading of the arm centreline at arc length ``sigma``."""
    key = arm_xy.tobytes()
    if key not in _FRAMES:
        if len(_FRAMES) > 64:
            _FRAMES.clear()
        _FRAMES[key] = (arc_length(arm_xy), np.unwrap(tangent_headings(arm_xy)))
    s, h = _FRAMES[key]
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
    placed = _Placed()
    pop = rng.spawn(1)[0]  # its own stream: the scenery's draws stay where they were
    inst = -1
    rh, sw = net.road_half, cfg.sidewalk_width_m
    half_world = cfg.world_half_m
    for jn in net.junctions:
        if jn.is_roundabout:
            inst = _island(out, occ, jn, rng, inst)
    closures: list[Closure] = []
    cone_zone: list[tuple[int, bool, float, float]] = []  # arm, forward side, sigma range
    if construction:
        closures, cone_zone = _construction(net, rng, placed)
    # Parked cars scattered along the parking strips, away from junctions and construction.
    parked: list[tuple[float, float, float, float, float]] = []
    want = int(rng.integers(cfg.num_parked[0], cfg.num_parked[1] + 1))
    slots = _curb_slots(net, cfg, cone_zone)
    taken = np.zeros(len(slots), dtype=bool)
    if slots and want:
        order = rng.permutation(len(slots))[:want]
        for i in np.sort(order):
            _a, _f, x, y, yaw = slots[int(i)]
            length, width = float(rng.uniform(4.0, 5.0)), float(rng.uniform(1.75, 1.95))
            # Not geometry.wrap_angle: it differs in the last bit (worlds must not change).
            parked.append((x, y, float(wrap_angle(yaw)), length, width))
            placed.take(x, y, parked[-1][2], length, width)
            taken[int(i)] = True
    _roadworks(net, cfg, pop, placed)
    _parked_rows(slots, taken, cfg, pop, placed)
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
        out.boxes(),
        np.asarray(parked, dtype=np.float64).reshape(-1, 5),
        closures,
        bool(cone_zone),
        placed.agents(),
    )


def _construction(
    net: RoadNetwork, rng: np.random.Generator, placed: _Placed
) -> tuple[list[Closure], list[tuple[int, bool, float, float]]]:
    """A construction zone: a line of cones along (closing, on two-lane roads) the outer lane of one
    arm side and barriers at its start, as static agents of type OTHER.

    Returns:
        The lane closures and the zone as (arm, forward side, sigma from, sigma to).
    """
    w, n = net.lane_width, net.lanes_per_direction
    closures: list[Closure] = []
    cone_zone: list[tuple[int, bool, float, float]] = []
    lanes = [ln for ln in net.lanes if ln.kind == "arm" and ln.index == n - 1 and ln.length > 80]
    # A closure starts right after a junction, so no vehicle is ever caught inside it.
    starting = [
        ln
        for ln in lanes
        if (net.arms[ln.arm].start_junction if ln.forward else net.arms[ln.arm].end_junction) >= 0
    ]
    pool = starting or lanes
    if not pool:
        return closures, cone_zone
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
    cone = CONE_SIZE_M
    for sg in np.arange(sig0, sig1, 2.5):
        p, nrm, yaw = _frame(arm_xy, float(sg))
        q = p + d_line * nrm
        placed.add(q[0], q[1], yaw, cone, int(AgentType.OTHER), int(Material.CONE))
    start = sig0 if ln.forward else sig1
    # Barriers across the lane (closing) or the parking strip, side by side beyond the cone line.
    for k in range(3 if closes else 2):
        p, nrm, yaw = _frame(arm_xy, start)
        lat = (w + 0.9 + 0.95 * k) if closes else (n * w + 0.95 + 0.95 * k)
        q = p + side * lat * nrm
        placed.add(q[0], q[1], yaw + np.pi / 2, (0.9, 0.4, 1.0), int(AgentType.OTHER), int(Material.BARRIER))
    return closures, cone_zone


def _curb_slots(
    net: RoadNetwork, cfg: WorldConfig, cone_zone: list[tuple[int, bool, float, float]]
) -> list[tuple[int, bool, float, float, float]]:
    """Parking slots along every parking strip, away from junctions and the construction zone.

    Returns:
        (arm, forward side, x, y, yaw) per slot, in curb order (arm, side, along the arm).
    """
    w, n = net.lane_width, net.lanes_per_direction
    slots = []
    for a, arm in enumerate(net.arms):
        length = arc_length(arm.xy)[-1]
        for forward in (True, False):
            for sg in np.arange(22.0, length - 22.0, PARKING_SLOT_M):
                if any(z[0] == a and z[1] == forward and z[2] - 8 < sg < z[3] + 8 for z in cone_zone):
                    continue
                p, nrm, yaw = _frame(arm.xy, float(sg))
                q = p + (-1.0 if forward else 1.0) * (n * w + 1.2) * nrm
                if max(abs(q[0]), abs(q[1])) < cfg.map_size_m / 2 + cfg.margin_m / 2:
                    slots.append((a, forward, q[0], q[1], yaw if forward else yaw + np.pi))
    return slots


def _parked_rows(
    slots: list[tuple[int, bool, float, float, float]],
    taken: npt.NDArray[np.bool_],
    cfg: WorldConfig,
    rng: np.random.Generator,
    placed: _Placed,
) -> None:
    """Rows of parked vehicles in the free slots: along each curb, occupancy is a two-state Markov
    chain with the scene's drawn share ``cfg.parking_occupancy`` and mean row ``PARKED_ROW_SLOTS``."""
    share = float(rng.uniform(*cfg.parking_occupancy))
    if share <= 0 or not slots:
        return
    p_end = 1.0 / PARKED_ROW_SLOTS
    p_start = 1.0 if share >= 1 else min(share / ((1 - share) * PARKED_ROW_SLOTS), 1.0)
    classes = list(PARKED_CLASSES.values())
    probs = np.array([c[0] for c in classes])
    occupied, curb = False, None
    reach = cfg.map_size_m / 2 + PARKED_ROW_REACH_M
    for i, (a, forward, x, y, yaw) in enumerate(slots):
        if curb != (a, forward):
            curb, occupied = (a, forward), bool(rng.random() < share)
        else:
            occupied = bool(rng.random() >= p_end) if occupied else bool(rng.random() < p_start)
        if not occupied or taken[i] or max(abs(x), abs(y)) > reach:
            continue
        _p, kind, ln, wd, ht = classes[int(rng.choice(len(classes), p=probs / probs.sum()))]
        size = draw_size(rng, ln, wd, ht)
        h = float(wrap_angle(yaw))
        if placed.free(x, y, h, size[0], size[1], PARKED_GAP_M):
            mat = Material.VEHICLE if kind == AgentType.VEHICLE else Material.CYCLIST
            placed.add(x, y, h, size, int(kind), int(mat))


def _roadworks(
    net: RoadNetwork,
    cfg: WorldConfig,
    rng: np.random.Generator,
    placed: _Placed,
) -> None:
    """Kerbside road works: rows of cones or barriers in the parking strip of random arm sides,
    away from junctions (``cfg.num_roadworks`` zones, each object a static agent of type OTHER)."""
    w, n = net.lane_width, net.lanes_per_direction
    lim = cfg.map_size_m / 2 + cfg.margin_m / 2
    for _ in range(int(rng.integers(cfg.num_roadworks[0], cfg.num_roadworks[1] + 1))):
        a = int(rng.integers(len(net.arms)))
        arm_xy = net.arms[a].xy
        length = float(arc_length(arm_xy)[-1])
        span = float(rng.uniform(*ROADWORK_LENGTH_M))
        if length - 44.0 < span:
            continue
        forward = bool(rng.random() < 0.5)
        side = -1.0 if forward else 1.0
        sg = float(rng.uniform(22.0, length - 22.0 - span))
        end = sg + span
        barriers = bool(rng.random() < P_BARRIER_ROW)
        lat = n * w + (1.2 if barriers else float(rng.uniform(0.45, 1.9)))
        (bl0, bl1), (bw0, bw1), (bh0, bh1) = BARRIER_SIZE_M
        blen, bwid, bht = (
            float(rng.uniform(bl0, bl1)),
            float(rng.uniform(bw0, bw1)),
            float(rng.uniform(bh0, bh1)),
        )
        step = blen + float(rng.uniform(*BARRIER_GAP_M)) if barriers else float(rng.uniform(*CONE_SPACING_M))
        while sg < end:
            p, nrm, yaw = _frame(arm_xy, sg)
            q = p + side * lat * nrm
            if max(abs(q[0]), abs(q[1])) < lim:
                size, mat = (
                    ((blen, bwid, bht), Material.BARRIER) if barriers else (CONE_SIZE_M, Material.CONE)
                )
                if placed.free(q[0], q[1], yaw, size[0], size[1], 0.1):
                    placed.add(q[0], q[1], yaw, size, int(AgentType.OTHER), int(mat))
            sg += step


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
