"""Vehicle routes: a random walk through the lane graph (turns, lane changes, roundabout rings) to
the world edge, sampled on one uniform grid of arc length, and the bank that holds every route of
a scene in one array for vectorised lookups."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bevtraj.sim.parameters import (
    A_LAT,
    B_COMF,
    CHANGE_ROOM_M,
    EXIT_ROOM_M,
    MIN_CHANGE_ROOM_M,
    ROUTE_STEP,
    STRAIGHT_WEIGHT,
)
from bevtraj.sim.roads import Lane, RoadNetwork
from bevtraj.sim.scenery import Closure
from bevtraj.typing import NDArrayF, NDArrayI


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
        # gather in ``RouteBank`` with exactly ``np.interp``'s arithmetic.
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


class RouteBank:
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

    def lookup(self, offsets: NDArrayI, idx: NDArrayF) -> NDArrayF:
        """(..., 3) x, y, heading at fractional sample indices ``idx`` (A, ...) of the routes at
        ``offsets`` (A,); ``idx`` must lie within each route. Same arithmetic as ``np.interp``."""
        j = np.floor(idx)
        g = offsets.reshape((-1,) + (1,) * (idx.ndim - 1)) + j.astype(np.intp)
        arr = self.array
        lo, hi = arr[g], arr[g + 1]
        return (hi - lo) * (idx - j)[..., None] + lo


def build_route(
    net: RoadNetwork,
    closures: dict[int, Closure],
    rng: np.random.Generator,
    start: Lane,
    s0: float,
    b_comf: float = B_COMF,
) -> Route | None:
    """Random walk through the lane graph from ``start`` at lane position ``s0`` to the world edge.

    The advisory speed ``v_adv`` keeps the curvature limit and slows down for it at the driver's
    comfortable braking ``b_comf`` (m/s^2): brisk drivers brake later and harder for a turn.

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
                        tight.append((ln, conn, STRAIGHT_WEIGHT if conn.turn == "straight" else 1.0))
                    continue
                weight = (1.0 if change else 3.0) * (STRAIGHT_WEIGHT if conn.turn == "straight" else 1.0)
                cands.append((ln, conn, weight))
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
    v_adv = np.sqrt(np.minimum.accumulate((v_c2 + 2 * b_comf * s_arr)[::-1])[::-1] - 2 * b_comf * s_arr)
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


def route_points(r: Route, s: NDArrayF, extrapolate: bool = False) -> NDArrayF:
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
