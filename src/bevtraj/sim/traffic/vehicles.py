"""Vehicles and cyclists: their state, pose on the route (with lane-change offsets), and one 10 Hz
step of leader search, junction reservations, lane-change starts and IDM longitudinal control."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bevtraj.conventions import DT
from bevtraj.geometry import wrap_angle
from bevtraj.sim.parameters import (
    A_MIN,
    B_COMF,
    DRIVER_A_MAX,
    DRIVER_B_COMF,
    HEADWAY,
    JERK,
    LOOK,
    ROUTE_STEP,
    S0,
    SPEED_WANDER,
    SPEED_WANDER_S,
    VEHICLE_CLASSES,
)
from bevtraj.sim.roads import RoadNetwork
from bevtraj.sim.scenery import draw_size
from bevtraj.sim.traffic.junctions import NO_SIGNALS, Signals, grant_junctions, next_junction, ring_mergers
from bevtraj.sim.traffic.routes import Route, RouteBank, route_points
from bevtraj.typing import NDArrayB, NDArrayF


@dataclass
class Vehicle:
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
    offset: int = -1  # rows of its route in the scene's RouteBank
    b_comf: float = B_COMF  # the driver's IDM comfortable braking (m/s^2)
    mood: float = 1.0  # the driver's wandering desired-speed factor (see SPEED_WANDER)
    wander: float = 0.0  # its standard-normal state
    ego: bool = False


@dataclass
class ParkedCars:
    """Parked cars as obstacles: centres (P, 2), lengths (P,), widths (P,)."""

    xy: NDArrayF
    length: NDArrayF
    width: NDArrayF


@dataclass(frozen=True)
class Driver:
    """A drawn vehicle and its driver: size (length, width, height m), desired speed (m/s), IDM
    maximum acceleration and comfortable braking (m/s^2)."""

    size: tuple[float, float, float]
    v_des: float
    a_max: float
    b_comf: float


def draw_vehicle(rng: np.random.Generator, speed_factor: float) -> Driver:
    """A vehicle of a random class with its driver.

    Args:
        rng: The traffic generator.
        speed_factor: The scene's speed class factor on the class's desired speed range.

    Returns:
        The vehicle and driver.
    """
    kinds = list(VEHICLE_CLASSES)
    k = kinds[int(rng.choice(len(kinds), p=[VEHICLE_CLASSES[n][0] for n in kinds]))]
    _p, ln, wd, ht, vd = VEHICLE_CLASSES[k]
    size = draw_size(rng, ln, wd, ht)
    v_des = float(rng.uniform(*vd)) * speed_factor
    return Driver(size, v_des, float(rng.uniform(*DRIVER_A_MAX[k])), float(rng.uniform(*DRIVER_B_COMF)))


def _smooth(u: NDArrayF) -> NDArrayF:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


def lateral(v: Vehicle, s: NDArrayF) -> NDArrayF:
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


def vehicle_pose(v: Vehicle) -> NDArrayF:
    """(x, y, heading) of the vehicle: the physical points (route + lateral offset) of the two
    neighbouring route samples, interpolated, so lane-change joints stay continuous."""
    r = v.route
    i = v.s / ROUTE_STEP
    k = int(min(max(np.floor(i), 0), len(r.xy) - 2))
    f = float(np.clip(i - k, 0.0, 1.0))
    if r.maneuvers:
        d = lateral(v, np.array([k, k + 1], dtype=np.float64) * ROUTE_STEP)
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
    return np.array([xy[0], xy[1], float(wrap_angle(np.asarray(h)))])


def vehicle_poses(vehicles: list[Vehicle], bank: RouteBank) -> NDArrayF:
    """(V, 3) ``pose`` of every vehicle; those not changing lanes in one vectorised pass."""
    out = np.zeros((len(vehicles), 3))
    plain = [i for i, v in enumerate(vehicles) if not v.route.maneuvers]
    for i, v in enumerate(vehicles):
        if v.route.maneuvers:
            out[i] = vehicle_pose(v)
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
        out[plain, 2] = wrap_angle(p[:, 2])
    return out


def step_vehicles(
    vehicles: list[Vehicle],
    parked: ParkedCars,
    bank: RouteBank,
    holders: dict[int, set[int]],
    conflicts: dict[int, set[int]],
    net: RoadNetwork,
    cw_busy: NDArrayB,
    signals: Signals = NO_SIGNALS,
    t_s: float = 0.0,
    wander: np.random.Generator | None = None,
) -> None:
    """One 10 Hz step of every live vehicle (see module docstring).

    Args:
        vehicles: Every vehicle of the scene (dead ones are skipped).
        parked: Parked cars (obstacles).
        bank: Every route's samples.
        holders: Vehicles (ids) holding each junction connector.
        conflicts: Conflicting connectors of each connector.
        net: The road network.
        cw_busy: (C,) crosswalks with a pedestrian on or about to step on.
        signals: The scene's traffic lights.
        t_s: Scene time of the step (s).
        wander: Generator of the desired-speed wander (None: no wander).
    """
    live = [v for v in vehicles if v.alive]
    if not live:
        return
    if wander is not None:
        _wander(live, wander)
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
            d[i] = lateral(v, s_cl[i])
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
    grant_junctions(live, lead_gap, jl, holders, conflicts, net, signals, t_s)
    _start_lane_changes(live, obs_xy, obs_len, obs_v, lens, thr)
    merging = ring_mergers(live)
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
        nxt = next_junction(v)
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
        v0 = max(min(v.v_des * v.mood, v.route.advisory(v.s)), 0.5)
        star = S0 + v.v * HEADWAY + v.v * (v.v - vl) / (2 * np.sqrt(v.a_max * v.b_comf))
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


def _wander(live: list[Vehicle], rng: np.random.Generator) -> None:
    """Advance every live vehicle's desired-speed wander by one step: a standard-normal
    Ornstein-Uhlenbeck state with time constant ``SPEED_WANDER_S`` gives the factor
    ``1 + SPEED_WANDER * state``, clipped (and capped at 1 for the ego)."""
    keep = 1.0 - DT / SPEED_WANDER_S
    kick = math.sqrt(1.0 - keep * keep)
    noise = rng.standard_normal(len(live))
    for v, n in zip(live, noise.tolist(), strict=True):
        v.wander = keep * v.wander + kick * n
        mood = 1.0 + SPEED_WANDER * min(max(v.wander, -2.5), 2.5)
        v.mood = min(mood, 1.0) if v.ego else mood


def _start_lane_changes(
    live: list[Vehicle], obs_xy: NDArrayF, obs_len: NDArrayF, obs_v: NDArrayF, lens: NDArrayF, thr: NDArrayF
) -> None:
    """Lane-change starts: gap acceptance on the destination lane (obstacles: live vehicles, then
    parked cars; ``thr`` (A, O) is the lateral distance below which an obstacle is in a path)."""
    for i, v in enumerate(live):
        for k, (st, en, earliest, latest, _d0) in enumerate(v.route.maneuvers):
            if not np.isnan(v.man_start[k]) or not (earliest <= v.s <= latest + 20) or v.s < st:
                continue
            rows = np.arange(len(obs_xy))
            # Extrapolated behind the route start: a vehicle placed mid-lane must still see who
            # comes up from behind in the lane it merges into.
            look = route_points(v.route, v.s + LOOK, extrapolate=True)
            dd = np.linalg.norm(look[:, None] - obs_xy[None], axis=-1)
            kb = dd.argmin(axis=0)
            near = (dd[kb, rows] < thr[i]) & (rows != i)
            al = LOOK[kb]
            back = (lens[i] + obs_len) / 2 + 6 + 2.5 * np.maximum(obs_v - v.v, 0)
            front = (lens[i] + obs_len) / 2 + 4 + 1.0 * np.maximum(v.v - obs_v, 0)
            if not (near & (al > -back) & (al < front)).any():
                v.man_start[k] = v.s
                v.man_len[k] = float(max(12.0, min(2.5 * v.v + 6, en - 8 - v.s)))
