"""Traffic at 10 Hz on the lane graph: vehicles and cyclists with IDM car following, curvature
speed limits, junction reservations (stop / yield), roundabout entry by gap acceptance against the
ring traffic, lane changes with gap acceptance, construction closures; pedestrians on sidewalks and
crosswalks (vehicles yield to them); parked cars.

A Python loop runs over time steps and agents; every per-step geometric query (route samples
around each vehicle, who is in whose path, vehicle poses) is one vectorised numpy expression over
all agents (routes live in one ``_RouteBank`` array).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from bevtraj.conventions import DT, AgentType
from bevtraj.geometry import arc_length, left_normals, resample_uniform
from bevtraj.sim.config import EGO_MIN_SPEED, EGO_ROUTE_EXTRA_M, EGO_ROUTE_SLACK, WorldConfig
from bevtraj.sim.roads import Lane, RoadNetwork
from bevtraj.sim.scenery import Closure, Scenery
from bevtraj.typing import NDArrayF

A_LAT = 2.2  # comfortable lateral acceleration (m/s^2)
B_COMF = 2.0  # comfortable braking (m/s^2)
A_MIN = -8.0  # hardest braking (m/s^2)
JERK = 12.0  # jerk bound (m/s^3)
S0 = 2.5  # IDM stand-still gap (m)
HEADWAY = 1.3  # IDM time headway (s)
ROUTE_STEP = 0.5
CHANGE_ROOM_M = 45.0  # lane left before a junction for a comfortable lane change onto a turn lane
MIN_CHANGE_ROOM_M = 36.0  # the least a lane change needs: 5 m run-up, 5 m to start, 25 m to end, slack
EGO_FALLBACK_TRIES = 80
LOOK = np.arange(-24.0, 66.0, 2.0)  # path samples around a vehicle (m along its route)
EXIT_ROOM_M = 16.0  # a ring exit closer than this to a crosswalk makes vehicles wait on the ring
RING_HEADWAY = 2.0  # s a ring vehicle must stay behind an entering one once it has merged


@dataclass
class Route:
    """A vehicle's path through the lane graph, sampled every ``ROUTE_STEP`` metres.

    Attributes:
        xy: (M, 2) path; heading: (M,) unwrapped; v_adv: (M,) advisory speed (curvature, braking).
        junctions: (connector id, junction id, s_in, s_out) per junction crossing.
        crossings: (crosswalk id, s_in, s_out) per crosswalk crossing.
        maneuvers: (seg_start, seg_end, earliest, latest, d0) lateral lane changes, d0 = start offset.
        ring_nodes: (ring lane id, s) where the route enters a roundabout ring segment.
    """

    xy: NDArrayF
    heading: NDArrayF
    v_adv: NDArrayF
    junctions: list[tuple[int, int, float, float]]
    crossings: list[tuple[int, float, float]]
    maneuvers: list[tuple[float, float, float, float, float]]
    ring_nodes: list[tuple[int, float]] = field(default_factory=list)
    pad: NDArrayF = field(init=False, repr=False)
    v_list: list[float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # (M + 1, 3) x, y, heading with the last sample repeated: lets many route lookups be one
        # gather in ``_RouteBank`` with exactly ``np.interp``'s arithmetic.
        cols = np.column_stack((self.xy, self.heading))
        self.pad = np.concatenate((cols, cols[-1:]))
        self.v_list = self.v_adv.tolist()

    @property
    def length(self) -> float:
        return (len(self.xy) - 1) * ROUTE_STEP

    def advisory(self, s: float) -> float:
        """``v_adv`` at route position ``s`` (same result as ``np.interp`` on the sample grid)."""
        v = self.v_list
        j = int(s / ROUTE_STEP) if s > 0 else 0
        if s <= 0 or j >= len(v) - 1:
            return v[0] if s <= 0 else v[-1]
        x0 = j * ROUTE_STEP
        if s == x0:
            return v[j]
        return (v[j + 1] - v[j]) / ((j + 1) * ROUTE_STEP - x0) * (s - x0) + v[j]


class _RouteBank:
    """The padded samples of every vehicle's route in one array, so that per-step lookups over all
    live vehicles are single vectorised gathers."""

    def __init__(self) -> None:
        self._parts: list[NDArrayF] = []
        self._size = 0
        self._array: NDArrayF | None = None

    def add(self, route: Route) -> int:
        """Store a route; returns its row offset."""
        offset = self._size
        self._parts.append(route.pad)
        self._size += len(route.pad)
        self._array = None
        return offset

    @property
    def array(self) -> NDArrayF:
        if self._array is None:
            self._array = np.concatenate(self._parts) if self._parts else np.zeros((0, 3))
        return self._array

    def lookup(self, offsets: npt.NDArray[np.intp], idx: NDArrayF) -> NDArrayF:
        """(..., 3) x, y, heading at fractional sample indices ``idx`` (A, ...) of the routes at
        ``offsets`` (A,); ``idx`` must lie within each route. Same arithmetic as ``np.interp``."""
        j = np.floor(idx)
        g = offsets.reshape((-1,) + (1,) * (idx.ndim - 1)) + j.astype(np.intp)
        arr = self.array
        lo, hi = arr[g], arr[g + 1]
        return (hi - lo) * (idx - j)[..., None] + lo


@dataclass
class _Vehicle:
    row: int
    kind: int
    size: tuple[float, float, float]
    v_des: float
    a_max: float
    route: Route
    s: float
    v: float
    a: float = 0.0
    man_start: list[float] = field(default_factory=list)  # NaN until started
    man_len: list[float] = field(default_factory=list)
    granted: int = -1  # connector currently reserved
    pose: NDArrayF = field(default_factory=lambda: np.zeros(3))
    stop_done: bool = False
    alive: bool = True
    offset: int = -1  # rows of its route in the scene's _RouteBank


@dataclass
class Tracks:
    """Every agent of a scene over T steps (see ``Scene`` for the layout).

    Attributes:
        types: (A,) AgentType; sizes: (A, 3); positions: (A, T, 2); headings: (A, T); valid: (A, T).
        ego: Row of the ego; parked: (A,) True for parked cars.
        lane_of: (A, T) int lane id the vehicle's route is on (-1 where not a moving vehicle).
    """

    types: npt.NDArray[np.int64]
    sizes: NDArrayF
    positions: NDArrayF
    headings: NDArrayF
    valid: npt.NDArray[np.bool_]
    ego: int
    parked: npt.NDArray[np.bool_]
    heavy: bool


def _smooth(u: NDArrayF) -> NDArrayF:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


def _build_route(
    net: RoadNetwork, closures: dict[int, Closure], rng: np.random.Generator, start: Lane, s0: float
) -> Route | None:
    """Random walk through the lane graph from ``start`` at lane position ``s0`` to the world edge.

    Returns None when the walk is stuck (every way on is closed or needs a lane change without the
    room for it, or the lane dead-ends inside the world): the caller then tries elsewhere, so a
    vehicle never vanishes in the middle of the map.
    """
    segs: list[tuple[Lane, float, float]] = []  # lane, from s, to s (lane coordinates)
    lane, s_from = start, s0
    phys_index = start.index
    maneuvers_lane: list[tuple[int, int, float]] = []  # seg index, entering lane index, earliest s
    for _ in range(12):
        group = net.arm_lanes(lane.arm, lane.forward) if lane.kind == "arm" else [lane]
        cands = []
        tight = []  # lane changes with less than the comfortable room (used only when stuck)
        room = lane.length - s_from
        for ln in group:
            for c in ln.successors:
                conn = net.lanes[c]
                nxt = net.lanes[conn.successors[0]]
                cl = closures.get(nxt.id)
                if cl is not None and cl.s0 < 15:
                    continue  # no turning into a closed lane
                change = ln.index != phys_index
                if change and room < CHANGE_ROOM_M:
                    if room >= MIN_CHANGE_ROOM_M:
                        tight.append((ln, conn, 1.0))
                    continue
                cands.append((ln, conn, 1.0 if change else 3.0))
        cands = cands or tight
        if lane.kind == "arm" and not cands and (lane.successors or lane.junction >= 0):
            return None  # stuck before a junction
        if lane.kind != "arm" or not cands:
            segs.append((lane, s_from, lane.length))
            if lane.kind == "arm" and phys_index != lane.index:
                maneuvers_lane.append((len(segs) - 1, phys_index, s_from))
            if lane.kind != "arm" or not lane.successors:
                break
        w = np.array([c[2] for c in cands])
        dest, conn, _w = cands[int(rng.choice(len(cands), p=w / w.sum()))]
        if lane.kind == "arm":
            segs.append((dest, s_from, dest.length))
            if dest.index != phys_index:
                cl = closures.get(dest.id)
                earliest = s_from + 5 if cl is None else max(s_from + 5, cl.s1 + 3)
                maneuvers_lane.append((len(segs) - 1, phys_index, earliest))
        segs.append((conn, 0.0, conn.length))
        lane = net.lanes[conn.successors[0]]
        if conn.turn == "entry":
            ring_exit = _ring_walk(net, rng, lane, segs)
            if ring_exit is None:
                return None
            lane = ring_exit
        s_from, phys_index = 0.0, lane.index
        # The lane a connector ends on is the physical lane; a closure ahead forces a change later.
    else:
        return None
    # Sample the pieces on one uniform grid of true arc length, so equal route steps are equal
    # distances (a lateral jump where a lane change starts is compensated by the offset d0).
    lengths = np.array([max(b - a, 0.0) for _l, a, b in segs])
    starts = np.concatenate(([0.0], np.cumsum(lengths)))
    total = float(starts[-1])
    if total < ROUTE_STEP * 2:
        return None
    grid = np.arange(0.0, total, ROUTE_STEP)
    piece = np.clip(np.searchsorted(starts, grid, side="right") - 1, 0, len(segs) - 1)
    xs, ys, hs, ks = (np.zeros(len(grid)) for _ in range(4))
    for k, (lane_, a, _b) in enumerate(segs):
        m = piece == k
        if not m.any():
            continue
        loc = a + grid[m] - starts[k]
        xs[m] = np.interp(loc, lane_.s, lane_.xy[:, 0])
        ys[m] = np.interp(loc, lane_.s, lane_.xy[:, 1])
        hs[m] = np.interp(loc, lane_.s, np.unwrap(lane_.heading))
        ks[m] = np.interp(loc, lane_.s, lane_.curvature)
    seg_start = [(float(starts[k]), float(starts[k + 1])) for k in range(len(segs))]
    pieces, head, kap = [np.stack((xs, ys), 1)], [hs], [ks]
    xy = np.concatenate(pieces)
    heading = np.unwrap(np.concatenate(head))
    kappa = np.abs(np.concatenate(kap))
    kappa = np.convolve(kappa, np.ones(5) / 5, mode="same")
    v_c2 = A_LAT / np.maximum(kappa, 1e-4)
    s_arr = np.arange(len(xy)) * ROUTE_STEP
    v_adv = np.sqrt(np.minimum.accumulate((v_c2 + 2 * B_COMF * s_arr)[::-1])[::-1] - 2 * B_COMF * s_arr)
    junctions, crossings = [], []
    exit_starts = [seg_start[k][0] for k, (ln_, _a, _b) in enumerate(segs) if ln_.turn == "exit"]
    ring_nodes = []
    for k, (lane_, _a, _b) in enumerate(segs):
        if lane_.kind == "connector" and lane_.turn != "exit":  # leaving a ring needs no grant
            junctions.append((lane_.id, lane_.junction, seg_start[k][0], seg_start[k][1]))
        if lane_.kind == "ring":
            ring_nodes.append((lane_.id, seg_start[k][0]))
    for ci, cw in enumerate(net.crosswalks):
        rel = xy - cw.center
        c, s = np.cos(cw.heading), np.sin(cw.heading)
        along, across = rel @ np.array([c, s]), rel @ np.array([-s, c])
        inside = (np.abs(along) < cw.half_along + 0.3) & (np.abs(across) < cw.half_across)
        if inside.any():
            idx = np.flatnonzero(inside)
            s_in = idx[0] * ROUTE_STEP
            # Too little room between a ring exit and the crosswalk for a truck: wait on the ring
            # before the exit instead of half out of it (ring traffic then queues behind, in lane).
            for st_exit in exit_starts:
                if 0 <= s_in - st_exit < EXIT_ROOM_M:
                    s_in = st_exit
            crossings.append((ci, s_in, idx[-1] * ROUTE_STEP))
    maneuvers = []
    for k, entering, earliest in maneuvers_lane:
        lane_, a, _b = segs[k]
        st, en = seg_start[k]
        d0 = (lane_.index - entering) * net.lane_width
        e = st + (earliest - a)
        maneuvers.append((st, en, e, en - 25.0, d0))
        if en - 25.0 - e < 5:
            return None
    return Route(xy, heading, v_adv, junctions, crossings, maneuvers, ring_nodes)


def _ring_walk(
    net: RoadNetwork, rng: np.random.Generator, ring: Lane, segs: list[tuple[Lane, float, float]]
) -> Lane | None:
    """Drive round a roundabout from ring segment ``ring`` to a random exit (never the arm the
    vehicle came from); appends the ring segments and the exit arc to ``segs``.

    Returns:
        The outgoing arm lane, or None when no exit is reachable.
    """
    exits: dict[int, int] = {}  # outgoing arm -> exit connector
    came_from = segs[-2][0].arm if len(segs) >= 2 else -1
    for ln in net.lanes:
        if ln.kind == "connector" and ln.turn == "exit" and ln.junction == ring.junction:
            arm = net.lanes[ln.successors[0]].arm
            if arm != came_from:
                exits[arm] = ln.id
    if not exits:
        return None
    target = exits[sorted(exits)[int(rng.integers(len(exits)))]]
    lane = ring
    for _ in range(len(net.lanes)):
        segs.append((lane, 0.0, lane.length))
        if target in lane.successors:
            conn = net.lanes[target]
            segs.append((conn, 0.0, conn.length))
            return net.lanes[conn.successors[0]]
        lane = net.lanes[next(c for c in lane.successors if net.lanes[c].kind == "ring")]
    return None


def _ring_clear(v: _Vehicle, s_node: float, live: list[_Vehicle]) -> bool:
    """Gap acceptance at a roundabout entry: ``v`` may take the entry that merges onto the ring at
    its route position ``s_node`` only if no vehicle committed to the ring is near that node or
    would reach it before ``v`` has merged with ``RING_HEADWAY`` to spare.

    Vehicles still waiting at another entry are not committed (else entries could wait on each
    other all round the ring).
    """
    node = v.route.ring_nodes[[s for _, s in v.route.ring_nodes].index(s_node)][0]
    dist = s_node - v.s + v.size[0] / 2 + 2.0
    t_me = 2.0 * dist / (v.v + 4.5)  # time to have merged: accelerating from v to the arc speed
    for u in live:
        if u is v:
            continue
        at = [s for lane_id, s in u.route.ring_nodes if lane_id == node]
        if not at:
            continue
        entry = next((j for j in u.route.junctions if _is_ring_entry(j, u)), None)
        committed = entry is None or u.granted == entry[0] or u.s + u.size[0] / 2 > entry[2] + 0.2
        if not committed:
            continue
        d = at[0] - u.s  # centre of u to the node along u's route
        reach = max(u.v, 4.0) * (t_me + RING_HEADWAY) + u.size[0] / 2
        if -(u.size[0] / 2 + v.size[0] / 2 + 2.5) < d < reach:
            return False
    return True


def _merging(live: list[_Vehicle]) -> dict[int, list[tuple[_Vehicle, float]]]:
    """Vehicles between their roundabout yield line and the end of their merge, by ring node:
    ring traffic treats each as a leader at its distance to the node (its arc is off their path,
    so the path-based leader search would not see it before the merge)."""
    out: dict[int, list[tuple[_Vehicle, float]]] = {}
    for e in live:
        for conn, _junc, s_in, s_node in e.route.junctions:
            if not _is_ring_entry((conn, _junc, s_in, s_node), e):
                continue
            half = e.size[0] / 2
            if (e.granted == conn or e.s + half > s_in) and e.s - half < s_node + 2.0:
                node = next(k for k, s in e.route.ring_nodes if abs(s - s_node) < 1e-6)
                out.setdefault(node, []).append((e, s_node))
    return out


def _is_ring_entry(j: tuple[int, int, float, float], u: _Vehicle) -> bool:
    """Whether junction crossing ``j`` of ``u``'s route is a roundabout entry (it ends on a ring node)."""
    return any(abs(s - j[3]) < 1e-6 for _, s in u.route.ring_nodes)


def _conflicts(net: RoadNetwork) -> dict[int, set[int]]:
    """Connector pairs of one junction whose traffic can touch (cross, merge, diverge).

    Two paths conflict where they come closer than a lane width, or closer than the swept width
    of a truck on one of them (angled by the heading difference) next to a truck on the other:
    two trucks turning side by side into adjacent lanes do collide.
    """
    out: dict[int, set[int]] = {}
    conns = [ln for ln in net.lanes if ln.kind == "connector"]
    for a in conns:
        out[a.id] = set()
    # Roundabout arcs never cross each other: entries yield to the ring by gap acceptance instead.
    conns = [c for c in conns if c.turn not in ("entry", "exit")]
    half_l, half_w = _SIZES["truck"][1][1] / 2, _SIZES["truck"][2][1] / 2
    for i, a in enumerate(conns):
        for b in conns[i + 1 :]:
            if a.junction != b.junction:
                continue
            d = np.linalg.norm(a.xy[::2, None] - b.xy[None, ::2], axis=-1)
            theta = a.heading[::2, None] - b.heading[None, ::2]
            sweep = half_l * np.abs(np.sin(theta)) + half_w * np.abs(np.cos(theta)) + half_w + 0.3
            if d.min() < 0.85 * net.lane_width or (d < sweep).any():
                out[a.id].add(b.id)
                out[b.id].add(a.id)
    return out


_SIZES = {  # (prob, length, width, height ranges, desired speed range)
    "car": (0.62, (4.0, 5.0), (1.75, 1.95), (1.4, 1.65), (9.0, 13.5)),
    "van": (0.26, (4.7, 5.6), (1.9, 2.1), (1.8, 2.3), (8.5, 12.5)),
    "truck": (0.12, (8.0, 11.0), (2.4, 2.55), (3.0, 3.6), (7.5, 11.0)),
}


def _vehicle_size(rng: np.random.Generator) -> tuple[tuple[float, float, float], float, float]:
    kinds = list(_SIZES)
    k = kinds[int(rng.choice(len(kinds), p=[_SIZES[n][0] for n in kinds]))]
    _p, ln, wd, ht, vd = _SIZES[k]
    size = (float(rng.uniform(*ln)), float(rng.uniform(*wd)), float(rng.uniform(*ht)))
    return size, float(rng.uniform(*vd)), 1.2 if k == "truck" else 2.0


@dataclass
class _Ped:
    row: int
    path: NDArrayF
    s_path: NDArrayF
    speed: float
    s: float
    cross: tuple[int, float, float] | None  # crosswalk id, path s in, path s out
    crossing: bool = False
    pause_until: int = -1
    alive: bool = True


def _ped_paths(
    net: RoadNetwork, cfg: WorldConfig, rng: np.random.Generator, count: int
) -> list[tuple[NDArrayF, NDArrayF, tuple[int, float, float] | None]]:
    """Sidewalk walks, some crossing at a crosswalk: (path (M, 2), its arc length (M,), crossing)."""
    out: list[tuple[NDArrayF, NDArrayF, tuple[int, float, float] | None]] = []
    rh, sw = net.road_half, cfg.sidewalk_width_m
    lim = cfg.map_size_m / 2
    for _ in range(count * 4):
        if len(out) >= count:
            break
        a = int(rng.integers(len(net.arms)))
        arm = net.arms[a]
        sig = arc_length(arm.xy)
        nrm = left_normals(arm.xy)
        side = float(rng.choice([-1.0, 1.0]))
        off = side * (rh + sw / 2) + rng.uniform(-0.4, 0.4)
        line = arm.xy + off * nrm
        ends = [(arm.start_junction, 0.0), (arm.end_junction, sig[-1])]
        j_end = [e for e in ends if e[0] >= 0]
        if j_end and rng.random() < 0.5:
            _j, at = j_end[int(rng.integers(len(j_end)))]
            mid = 2.5 if at == 0.0 else sig[-1] - 2.5
            walk = float(rng.uniform(6, 25))
            far = mid + walk if at == 0.0 else mid - walk
            k_far, k_mid = int(np.argmin(np.abs(sig - far))), int(np.argmin(np.abs(sig - mid)))
            first = line[k_far : k_mid : (-1 if k_far > k_mid else 1)]
            other = arm.xy - off * nrm
            back = other[k_mid : k_far : (1 if k_far > k_mid else -1)]
            across = np.linspace(line[k_mid], other[k_mid], 12)
            path = resample_uniform(np.concatenate((first, across, back)), 0.25)
            if max(np.abs(path).max(axis=0)) > lim + 40:
                continue
            s_path = arc_length(path)
            cw = [
                ci
                for ci, c in enumerate(net.crosswalks)
                if c.arm == a and np.linalg.norm(c.center - arm.xy[k_mid]) < 3
            ]
            rel = np.abs(
                path @ np.array([-nrm[k_mid, 1], nrm[k_mid, 0]]) * 0
                + np.linalg.norm(path - arm.xy[k_mid], axis=1)
            )
            on_road = np.flatnonzero(rel < rh + 0.3)
            cross = (
                (cw[0], float(s_path[on_road[0]]) - 0.6, float(s_path[on_road[-1]]) + 0.3)
                if (cw and len(on_road))
                else None
            )
            out.append((path, s_path, cross))
        else:
            k0 = int(rng.integers(len(sig)))
            length = float(rng.uniform(20, 45))
            k1 = int(np.clip(k0 + rng.choice([-1, 1]) * int(length / 0.5), 0, len(sig) - 1))
            if abs(k1 - k0) < 10:
                continue
            seg = line[k0 : k1 : (1 if k1 > k0 else -1)]
            if np.abs(seg).max() > lim + 40:
                continue
            path = resample_uniform(seg, 0.25)
            out.append((path, arc_length(path), None))
    return out


def simulate(net: RoadNetwork, scenery: Scenery, cfg: WorldConfig, rng: np.random.Generator) -> Tracks:
    """Run the traffic of one scene.

    Args:
        net: Road network.
        scenery: Static objects (parked cars, construction closures).
        cfg: World configuration.
        rng: The scene's traffic generator.

    Returns:
        Tracks of every agent (the ego is a moving car valid over the whole scene).
    """
    T = cfg.num_steps
    closures = {c.lane: c for c in scenery.closures}
    conflicts = _conflicts(net)
    heavy = bool(rng.random() < cfg.p_heavy_traffic)
    n_veh = int(rng.integers(cfg.num_vehicles[0], cfg.num_vehicles[1] + 1))
    if heavy:
        n_veh = min(int(n_veh * 1.7), cfg.vehicle_capacity)
    n_cyc = int(rng.integers(cfg.num_cyclists[0], cfg.num_cyclists[1] + 1))
    n_ped = int(rng.integers(cfg.num_pedestrians[0], cfg.num_pedestrians[1] + 1))
    types: list[int] = []
    sizes: list[tuple[float, float, float]] = []
    pos_rec: list[NDArrayF] = []
    head_rec: list[NDArrayF] = []
    valid_rec: list[npt.NDArray[np.bool_]] = []
    parked_flag: list[bool] = []

    def new_row(kind: int, size: tuple[float, float, float], parked: bool = False) -> int:
        types.append(kind)
        sizes.append(size)
        pos_rec.append(np.zeros((T, 2)))
        head_rec.append(np.zeros(T))
        valid_rec.append(np.zeros(T, dtype=bool))
        parked_flag.append(parked)
        return len(types) - 1

    # Parked cars: static vehicles.
    for x, y, yaw, length, width in scenery.parked:
        r = new_row(AgentType.VEHICLE, (float(length), float(width), float(rng.uniform(1.45, 1.7))), True)
        pos_rec[r][:] = (x, y)
        head_rec[r][:] = yaw
        valid_rec[r][:] = True
    arm_lanes = [ln for ln in net.lanes if ln.kind == "arm"]
    lim = cfg.map_size_m / 2 + cfg.margin_m / 2
    vehicles: list[_Vehicle] = []
    bank = _RouteBank()

    def occupied(lane: Lane, s: float, length: float) -> bool:
        p = np.array([np.interp(s, lane.s, lane.xy[:, 0]), np.interp(s, lane.s, lane.xy[:, 1])])
        alive = [v for v in vehicles if v.alive]
        if not alive:
            return False
        q = np.array([v.pose[:2] for v in alive]) - p
        reach = (length + np.array([v.size[0] for v in alive])) / 2 + 9.0
        return bool((np.hypot(q[:, 0], q[:, 1]) < reach).any())

    def place(
        kind: int, lane: Lane, s: float, size: tuple, v_des: float, a_max: float, ego: bool = False
    ) -> _Vehicle | None:
        cl = closures.get(lane.id)
        if cl is not None and s < cl.s1 + 5:
            return None
        if lane.successors and s > lane.length - size[0] / 2 - 3:
            return None
        route = None
        for _ in range(4):
            route = _build_route(net, closures, rng, lane, s)
            if route is not None:
                break
        if route is None or route.length < 10:
            return None
        if ego:
            need = v_des * T * DT * EGO_ROUTE_SLACK + EGO_ROUTE_EXTRA_M
            if route.length < need:
                v_des = (route.length - EGO_ROUTE_EXTRA_M) / (T * DT * EGO_ROUTE_SLACK)
                if v_des < EGO_MIN_SPEED:
                    return None
        veh = _Vehicle(-1, kind, size, v_des, a_max, route, 0.0, 0.0)
        veh.man_start = [np.nan] * len(route.maneuvers)
        veh.man_len = [0.0] * len(route.maneuvers)
        veh.v = min(v_des, float(route.v_adv[0])) * float(rng.uniform(0.7, 1.0))
        if route.junctions:
            # Never start too fast to stop comfortably at the first stop line (it may not be ours).
            room = route.junctions[0][2] - 0.3 - size[0] / 2 - S0
            veh.v = min(veh.v, float(np.sqrt(2 * B_COMF * max(room, 0.0))))
        return veh

    def add(veh: _Vehicle, t: int) -> None:
        veh.row = new_row(veh.kind, veh.size)
        veh.offset = bank.add(veh.route)
        vehicles.append(veh)
        _record(veh, t)

    def _record(veh: _Vehicle, t: int) -> None:
        veh.pose = _pose(veh)
        x, y, h = veh.pose
        pos_rec[veh.row][t] = (x, y)
        head_rec[veh.row][t] = h
        valid_rec[veh.row][t] = True

    def record_all(t: int) -> None:
        alive = [v for v in vehicles if v.alive]
        for v, pose in zip(alive, _poses(alive, bank), strict=True):
            v.pose = pose
            pos_rec[v.row][t] = pose[:2]
            head_rec[v.row][t] = pose[2]
            valid_rec[v.row][t] = True

    # The ego: a car well inside the map, heading for a junction when there is one.
    def place_ego(lane: Lane, s: float) -> int:
        """Row of the ego placed at ``s`` on ``lane``, or -1 when the spot is taken."""
        size = (float(rng.uniform(4.4, 4.9)), float(rng.uniform(1.8, 1.95)), float(rng.uniform(1.5, 1.7)))
        veh = place(AgentType.VEHICLE, lane, s, size, float(rng.uniform(8, 12)), 2.0, ego=True)
        if veh is None:
            return -1
        add(veh, 0)
        return veh.row

    ego_row = -1
    for _ in range(60):
        lane = arm_lanes[int(rng.integers(len(arm_lanes)))]
        if lane.junction < 0 and net.junctions and rng.random() < 0.8:
            continue
        s = float(rng.uniform(0, max(lane.length - 30, 1)))
        if lane.junction >= 0:
            s = float(np.clip(lane.length - rng.uniform(30, 90), 0, lane.length))
        p = np.array([np.interp(s, lane.s, lane.xy[:, 0]), np.interp(s, lane.s, lane.xy[:, 1])])
        if max(abs(p[0]), abs(p[1])) > cfg.ego_half_m:
            continue
        ego_row = place_ego(lane, s)
        if ego_row >= 0:
            break
    if ego_row < 0:
        # Rare layouts (a road clipping the map) defeat the random draws: try every spot in the
        # ego square, in a random order, before giving up.
        spots = [
            (ln, float(s))
            for ln in arm_lanes
            for s, p in zip(ln.s[::20], ln.xy[::20], strict=True)
            if max(abs(p[0]), abs(p[1])) <= cfg.ego_half_m and s < ln.length - 30
        ]
        for k in rng.permutation(len(spots))[:EGO_FALLBACK_TRIES]:
            lane, s = spots[int(k)]
            ego_row = place_ego(lane, s)
            if ego_row >= 0:
                break
    if ego_row < 0:
        raise RuntimeError("sim: could not place the ego")
    # Other vehicles and cyclists.
    tries = 0
    want = [(AgentType.VEHICLE, n_veh - 1), (AgentType.CYCLIST, n_cyc)]
    for kind, count in want:
        placed = 0
        while placed < count and tries < 40 * (n_veh + n_cyc):
            tries += 1
            lane = arm_lanes[int(rng.integers(len(arm_lanes)))]
            if kind == AgentType.CYCLIST and lane.index != net.lanes_per_direction - 1:
                continue
            s = float(rng.uniform(0, lane.length))
            p = np.array([np.interp(s, lane.s, lane.xy[:, 0]), np.interp(s, lane.s, lane.xy[:, 1])])
            if max(abs(p[0]), abs(p[1])) > lim:
                continue
            if kind == AgentType.CYCLIST:
                size, v_des, a_max = (1.8, 0.7, 1.7), float(rng.uniform(4, 6.5)), 1.2
            else:
                size, v_des, a_max = _vehicle_size(rng)
            if occupied(lane, s, size[0]):
                continue
            veh = place(kind, lane, s, size, v_des, a_max)
            if veh is not None:
                add(veh, 0)
                placed += 1
    # Pedestrians.
    peds: list[_Ped] = []
    for path, s_path, cross in _ped_paths(net, cfg, rng, n_ped):
        size = (float(rng.uniform(0.5, 0.7)), float(rng.uniform(0.5, 0.7)), float(rng.uniform(1.55, 1.9)))
        ped = _Ped(
            new_row(AgentType.PEDESTRIAN, size), path, s_path, float(rng.uniform(0.9, 1.6)), 0.0, cross
        )
        peds.append(ped)
    cw_busy = np.zeros(len(net.crosswalks), dtype=bool)
    holders: dict[int, set[int]] = {c: set() for c in conflicts}
    entries = net.entry_lanes()
    spawn_p = cfg.spawn_rate_hz * DT * (1.6 if heavy else 1.0)

    prow = [i for i, p in enumerate(parked_flag) if p]  # parked cars never move
    parked_obs = _Parked(
        np.array([pos_rec[i][0] for i in prow]).reshape(-1, 2),
        np.array([sizes[i][0] for i in prow]),
        np.array([sizes[i][1] for i in prow]),
    )
    for t in range(T):
        if t > 0:
            _step_vehicles(vehicles, parked_obs, bank, holders, conflicts, net, cw_busy)
            record_all(t)
            for e in entries:
                if rng.random() < spawn_p and not occupied(e, 0.0, 12.0):
                    size, v_des, a_max = _vehicle_size(rng)
                    veh = place(AgentType.VEHICLE, e, 0.0, size, v_des, a_max)
                    if veh is not None:
                        add(veh, t)
        _step_peds(peds, vehicles, t, cw_busy, pos_rec, head_rec, valid_rec, net)
    if not valid_rec[ego_row].all():
        raise RuntimeError("sim: the ego left the world before the scene ended")
    return Tracks(
        np.asarray(types, dtype=np.int64),
        np.asarray(sizes, dtype=np.float64).reshape(-1, 3),
        np.stack(pos_rec),
        np.stack(head_rec),
        np.stack(valid_rec),
        ego_row,
        np.asarray(parked_flag, dtype=bool),
        heavy,
    )


def _lateral(v: _Vehicle, s: NDArrayF) -> NDArrayF:
    """The vehicle's lateral offset from its route at route positions ``s`` (any shape)."""
    d = np.zeros_like(s)
    if not v.route.maneuvers:
        return d
    for k, (st, en, _e, _l, d0) in enumerate(v.route.maneuvers):
        inside = (s >= st) & (s < en)
        if np.isnan(v.man_start[k]):
            d = np.where(inside, d0, d)
        else:
            prog = _smooth((s - v.man_start[k]) / v.man_len[k])
            d = np.where(inside, d0 * (1 - prog), d)
    return d


def _pose(v: _Vehicle) -> NDArrayF:
    """(x, y, heading) of the vehicle: the physical points (route + lateral offset) of the two
    neighbouring route samples, interpolated, so lane-change joints stay continuous."""
    r = v.route
    i = v.s / ROUTE_STEP
    k = int(min(max(np.floor(i), 0), len(r.xy) - 2))
    f = float(np.clip(i - k, 0.0, 1.0))
    if r.maneuvers:
        d = _lateral(v, np.array([k, k + 1], dtype=np.float64) * ROUTE_STEP)
        h2 = r.heading[k : k + 2]
        p0 = r.xy[k] + d[0] * np.array([-np.sin(h2[0]), np.cos(h2[0])])
        p1 = r.xy[k + 1] + d[1] * np.array([-np.sin(h2[1]), np.cos(h2[1])])
        xy = p0 * (1 - f) + p1 * f
        chord = p1 - p0
        h = float(np.arctan2(chord[1], chord[0]))
        if d[0] == d[1]:
            h = float(r.heading[k] * (1 - f) + r.heading[k + 1] * f)
    else:
        xy = r.xy[k] * (1 - f) + r.xy[k + 1] * f
        h = float(r.heading[k] * (1 - f) + r.heading[k + 1] * f)
    return np.array([xy[0], xy[1], float(np.arctan2(np.sin(h), np.cos(h)))])


def _poses(vehicles: list[_Vehicle], bank: _RouteBank) -> NDArrayF:
    """(V, 3) ``_pose`` of every vehicle; those not changing lanes in one vectorised pass."""
    out = np.zeros((len(vehicles), 3))
    plain = [i for i, v in enumerate(vehicles) if not v.route.maneuvers]
    for i, v in enumerate(vehicles):
        if v.route.maneuvers:
            out[i] = _pose(v)
    if plain:
        vs = [vehicles[i] for i in plain]
        idx = np.array([v.s for v in vs]) / ROUTE_STEP
        last = np.array([len(v.route.xy) - 2 for v in vs])
        k = np.minimum(np.maximum(np.floor(idx), 0), last).astype(np.intp)
        f = np.clip(idx - k, 0.0, 1.0)[:, None]
        g = np.array([v.offset for v in vs]) + k
        arr = bank.array
        p = arr[g] * (1 - f) + arr[g + 1] * f
        out[plain, :2] = p[:, :2]
        out[plain, 2] = np.arctan2(np.sin(p[:, 2]), np.cos(p[:, 2]))
    return out


@dataclass
class _Parked:
    """Parked cars as obstacles: centres (P, 2), lengths (P,), widths (P,)."""

    xy: NDArrayF
    length: NDArrayF
    width: NDArrayF


def _step_vehicles(
    vehicles: list[_Vehicle],
    parked: _Parked,
    bank: _RouteBank,
    holders: dict[int, set[int]],
    conflicts: dict[int, set[int]],
    net: RoadNetwork,
    cw_busy: npt.NDArray[np.bool_],
) -> None:
    live = [v for v in vehicles if v.alive]
    if not live:
        return
    # Obstacles: every live vehicle (pose at t-1) and the parked cars.
    poses = np.array([v.pose for v in live])  # (A, 3)
    lens = np.array([v.size[0] for v in live])
    wids = np.array([v.size[1] for v in live])
    speeds = np.array([v.v for v in live])
    n_park = len(parked.length)
    obs_xy = np.concatenate((poses[:, :2], parked.xy))
    obs_len = np.concatenate((lens, parked.length))
    obs_wid = np.concatenate((wids, parked.width))
    obs_h = np.concatenate((poses[:, 2], np.zeros(n_park)))
    obs_v = np.concatenate((speeds, np.zeros(n_park)))
    n_live = len(live)
    # Path samples of every live vehicle: physical (with lateral offset) and, while changing lanes,
    # the destination lane as well. One gather over all routes.
    route_len = np.array([v.route.length for v in live])
    samp = np.array([v.s for v in live])[:, None] + LOOK[None]  # (A, K)
    s_cl = np.clip(samp, 0, route_len[:, None])
    at = bank.lookup(np.array([v.offset for v in live]), s_cl / ROUTE_STEP)  # (A, K, 3)
    xy, heads = at[..., :2], at[..., 2]
    P = xy
    Q = np.full_like(xy, 1e6)
    turning = [i for i, v in enumerate(live) if v.route.maneuvers]
    if turning:
        d = np.zeros_like(s_cl)
        for i in turning:
            v = live[i]
            d[i] = _lateral(v, s_cl[i])
            mans = zip(v.man_start, v.route.maneuvers, strict=True)
            if any(not np.isnan(m) and v.s < en for m, (_st, en, *_r) in mans):
                Q[i] = xy[i]
        nrm = np.stack((-np.sin(heads), np.cos(heads)), -1)
        P = xy + d[..., None] * nrm
    OK = (samp >= 0) & (samp <= route_len[:, None])
    ox, oy = obs_xy[None, None, :, 0].astype(np.float32), obs_xy[None, None, :, 1].astype(np.float32)
    P32 = P.astype(np.float32)
    dist = (P32[:, :, None, 0] - ox) ** 2 + (P32[:, :, None, 1] - oy) ** 2  # (A, K, O) squared
    if (Q < 1e5).any():
        Q32 = Q.astype(np.float32)
        dist = np.minimum(dist, (Q32[:, :, None, 0] - ox) ** 2 + (Q32[:, :, None, 1] - oy) ** 2)
    dist = np.where(OK[:, :, None], dist, np.float32(1e12))
    kbest = dist.argmin(axis=1)  # (A, O)
    dmin = np.sqrt(np.take_along_axis(dist, kbest[:, None], axis=1)[:, 0])
    along = LOOK[kbest]
    thr = (wids[:, None] + obs_wid[None]) / 2 + 0.45
    path_h = np.take_along_axis(heads, kbest, axis=1)
    cosd = np.cos(obs_h[None] - path_h)
    inpath = (dmin < thr) & (cosd > 0.0)
    np.fill_diagonal(inpath[:, :n_live], False)
    gap = along - (lens[:, None] + obs_len[None]) / 2
    lead = np.where(inpath & (along > 0), gap, np.inf)
    jl = lead.argmin(axis=1)
    lead_gap = lead[np.arange(n_live), jl]
    lead_v = np.where(np.isfinite(lead_gap), obs_v[jl] * np.clip(cosd[np.arange(n_live), jl], 0, 1), 0.0)
    # Junction reservations, nearest-first, only for the first vehicle of each queue.
    order = np.argsort([_next_junction_dist(v) for v in live])
    for i in order:
        v = live[i]
        nxt = _next_junction(v)
        if v.granted >= 0:
            jinfo = [j for j in v.route.junctions if j[0] == v.granted]
            if jinfo and v.s - v.size[0] / 2 > jinfo[0][3] + 0.5:
                holders[v.granted].discard(id(v))
                v.granted, v.stop_done = -1, False
        if nxt is None or v.granted >= 0:
            continue
        conn, junc, s_in, _s_out = nxt
        dist_in = s_in - (v.s + v.size[0] / 2)
        if dist_in > max(v.v**2 / (2 * B_COMF), 0) + 12:
            continue
        if lead_gap[i] < dist_in - 0.5:
            ahead = int(jl[i])
            if not (ahead < n_live and live[ahead].granted >= 0 and _same_junction(live[ahead], junc)):
                continue
        if net.junctions[junc].stop_controlled and not v.stop_done:
            if v.v < 0.3 and dist_in < 4.0:
                v.stop_done = True
            else:
                continue
        if any(holders[c] for c in conflicts[conn]):
            continue
        if net.lanes[conn].turn == "entry" and not _ring_clear(v, _s_out, live):
            continue
        v.granted = conn
        holders[conn].add(id(v))
    # Lane-change starts: gap acceptance on the destination lane.
    for i, v in enumerate(live):
        for k, (st, en, earliest, latest, _d0) in enumerate(v.route.maneuvers):
            if not np.isnan(v.man_start[k]) or not (earliest <= v.s <= latest + 20) or v.s < st:
                continue
            rows = np.arange(len(obs_xy))
            # Extrapolated behind the route start: a vehicle placed mid-lane must still see who
            # comes up from behind in the lane it merges into.
            look = _route_points(v.route, v.s + LOOK, extrapolate=True)
            dd = np.linalg.norm(look[:, None] - obs_xy[None], axis=-1)
            kb = dd.argmin(axis=0)
            near = (dd[kb, rows] < thr[i]) & (rows != i)
            al = LOOK[kb]
            back = (lens[i] + obs_len) / 2 + 6 + 2.5 * np.maximum(obs_v - v.v, 0)
            front = (lens[i] + obs_len) / 2 + 4 + 1.0 * np.maximum(v.v - obs_v, 0)
            if not (near & (al > -back) & (al < front)).any():
                v.man_start[k] = v.s
                v.man_len[k] = float(max(12.0, min(2.5 * v.v + 6, en - 8 - v.s)))
    merging = _merging(live)
    # Longitudinal control: IDM on the nearest of leader / stop line / crosswalk / lane-change end /
    # a vehicle merging onto the ring ahead (projected onto this route).
    for i, v in enumerate(live):
        gaps = [lead_gap[i]]
        vls = [lead_v[i]]
        for node, s_at in v.route.ring_nodes:
            for e, s_node in merging.get(node, ()):
                proj = s_at - (s_node - e.s)  # e's position in v's route coordinates
                if e is not v and proj > v.s:
                    gaps.append(proj - v.s - (v.size[0] + e.size[0]) / 2)
                    vls.append(e.v)
        nxt = _next_junction(v)
        front = v.s + v.size[0] / 2
        if nxt is not None and v.granted != nxt[0] and nxt[2] - front > -0.5:
            gaps.append(nxt[2] - 0.3 - front)
            vls.append(0.0)
        for ci, s_in, _s_out in v.route.crossings:
            if cw_busy[ci] and s_in - front > -0.5:
                gaps.append(s_in - 0.8 - front)
                vls.append(0.0)
        for k, (st, _en, _e, latest, _d0) in enumerate(v.route.maneuvers):
            if np.isnan(v.man_start[k]) and st <= v.s <= latest + 20:
                gaps.append(latest + 20 - front)
                vls.append(0.0)
        kk = min(range(len(gaps)), key=gaps.__getitem__)
        g, vl = max(float(gaps[kk]), 0.01), float(vls[kk])
        v0 = max(min(v.v_des, v.route.advisory(v.s)), 0.5)
        star = S0 + v.v * HEADWAY + v.v * (v.v - vl) / (2 * np.sqrt(v.a_max * B_COMF))
        acc = v.a_max * (
            1 - (v.v / v0) ** 4 - (max(star, 0) / g) ** 2 if math.isfinite(g) else 1 - (v.v / v0) ** 4
        )
        acc = min(max(float(acc), A_MIN), v.a_max)
        jerk = JERK * (2.0 if acc < -3 else 1.0)
        acc = min(max(acc, v.a - jerk * DT), v.a + jerk * DT)
        v_new = v.v + acc * DT
        if v_new < 0:
            v_new, acc = 0.0, -v.v / DT
        v.s += 0.5 * (v.v + v_new) * DT
        v.v, v.a = v_new, acc
        if v.s >= v.route.length - 0.5:
            v.alive = False
            if v.granted >= 0:
                holders[v.granted].discard(id(v))


def _route_points(r: Route, s: NDArrayF, extrapolate: bool = False) -> NDArrayF:
    """Route points (K, 2) at route positions ``s`` (K,), clipped to the route, or with
    ``extrapolate`` continued straight along the end headings beyond it."""
    idx = np.clip(s, 0, r.length) / ROUTE_STEP
    grid = np.arange(len(r.xy))
    pts = np.stack((np.interp(idx, grid, r.xy[:, 0]), np.interp(idx, grid, r.xy[:, 1])), 1)
    if extrapolate:
        over = (s - np.clip(s, 0, r.length))[:, None]
        h = np.where(over[:, 0] < 0, r.heading[0], r.heading[-1])
        pts = pts + over * np.stack((np.cos(h), np.sin(h)), 1)
    return pts


def _next_junction(v: _Vehicle) -> tuple[int, int, float, float] | None:
    """The first junction crossing whose connector the vehicle has not fully left."""
    rear = v.s - v.size[0] / 2
    for j in v.route.junctions:
        if rear <= j[3] + 0.5:
            return j
    return None


def _next_junction_dist(v: _Vehicle) -> float:
    j = _next_junction(v)
    return np.inf if j is None else j[2] - (v.s + v.size[0] / 2)


def _same_junction(v: _Vehicle, junc: int) -> bool:
    return any(j[0] == v.granted and j[1] == junc for j in v.route.junctions)


def _step_peds(
    peds: list[_Ped],
    vehicles: list[_Vehicle],
    t: int,
    cw_busy: npt.NDArray[np.bool_],
    pos_rec: list[NDArrayF],
    head_rec: list[NDArrayF],
    valid_rec: list[npt.NDArray[np.bool_]],
    net: RoadNetwork,
) -> None:
    cw_busy[:] = False
    for p in peds:
        if p.alive and p.crossing and p.cross is not None:
            cw_busy[p.cross[0]] = True
    for p in peds:
        if not p.alive:
            continue
        if t > 0:
            move = p.speed * DT
            if p.cross is not None and not p.crossing and p.s <= p.cross[1] < p.s + move + 0.05:
                if _crosswalk_clear(p.cross[0], vehicles):
                    p.crossing = True
                    cw_busy[p.cross[0]] = True
                else:
                    move = max(p.cross[1] - p.s - 0.05, 0.0)
            if t < p.pause_until:
                move = 0.0
            p.s += move
            if p.crossing and p.cross is not None and p.s > p.cross[2] + 0.3:
                p.crossing = False
                p.cross = None
            if p.s >= p.s_path[-1]:
                p.alive = False
                continue
        k = int(np.clip(np.searchsorted(p.s_path, p.s) - 1, 0, len(p.path) - 2))
        f = (p.s - p.s_path[k]) / max(p.s_path[k + 1] - p.s_path[k], 1e-9)
        xy = p.path[k] * (1 - f) + p.path[k + 1] * f
        d = p.path[k + 1] - p.path[k]
        pos_rec[p.row][t] = xy
        head_rec[p.row][t] = float(np.arctan2(d[1], d[0]))
        valid_rec[p.row][t] = True
    del net


def _crosswalk_clear(ci: int, vehicles: list[_Vehicle]) -> bool:
    """A pedestrian may step onto crosswalk ``ci`` only if every vehicle bound for it can stop."""
    for v in vehicles:
        if not v.alive:
            continue
        for c, s_in, s_out in v.route.crossings:
            if c != ci:
                continue
            front, rear = v.s + v.size[0] / 2, v.s - v.size[0] / 2
            if rear > s_out:
                continue
            if front > s_in - 0.5:
                return False
            if s_in - front < v.v**2 / (2 * 3.0) + 4 + 2 * v.v:
                return False
    return True
