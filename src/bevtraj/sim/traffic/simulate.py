"""One scene's traffic at 10 Hz: parked cars, the ego, vehicles and cyclists placed on the lane
graph, pedestrians, and vehicles spawned at the world edge; every agent recorded each step."""

from __future__ import annotations

import numpy as np

from bevtraj.conventions import DT, AgentType
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.parameters import (
    A_MAX_VEHICLE,
    B_COMF,
    CLEARANCE_M,
    CYCLIST_A_MAX,
    CYCLIST_SIZE_M,
    CYCLIST_SPEED,
    EGO_FALLBACK_TRIES,
    EGO_JUNCTION_DISTANCE_M,
    EGO_MIN_SPEED,
    EGO_PLACEMENT_TRIES,
    EGO_ROUTE_EXTRA_M,
    EGO_ROUTE_SLACK,
    EGO_SIZE_M,
    EGO_SPEED,
    HEAVY_SPAWN_FACTOR,
    HEAVY_VEHICLE_FACTOR,
    MIN_ROUTE_M,
    P_EGO_TOWARDS_JUNCTION,
    PARKED_HEIGHT_M,
    PED_SIZE_M,
    PED_SPEED,
    PLACEMENT_TRIES_PER_AGENT,
    ROUTE_STEP,
    ROUTE_TRIES,
    S0,
    SPAWN_LENGTH_M,
    SPEED_CLASS_FACTORS,
    START_SPEED_FRACTION,
)
from bevtraj.sim.roads import Lane, RoadNetwork
from bevtraj.sim.scenery import Closure, Scenery, draw_size
from bevtraj.sim.traffic.junctions import build_signals, junction_conflicts
from bevtraj.sim.traffic.pedestrians import Pedestrian, crowd, pedestrian_paths, step_pedestrians, walk_path
from bevtraj.sim.traffic.recorder import TrackRecorder, Tracks
from bevtraj.sim.traffic.routes import RouteBank, build_route
from bevtraj.sim.traffic.vehicles import (
    Driver,
    ParkedCars,
    Vehicle,
    draw_vehicle,
    step_vehicles,
    vehicle_pose,
    vehicle_poses,
)


class _Fleet:
    """The scene's vehicles and cyclists: where one may be placed, its route, and its records."""

    def __init__(
        self,
        net: RoadNetwork,
        closures: dict[int, Closure],
        rng: np.random.Generator,
        recorder: TrackRecorder,
    ) -> None:
        self.net, self.closures, self.rng, self.recorder = net, closures, rng, recorder
        self.vehicles: list[Vehicle] = []
        self.bank = RouteBank()

    def occupied(self, lane: Lane, s: float, length: float) -> bool:
        """Whether a vehicle of ``length`` at ``s`` on ``lane`` would come too close to a live one."""
        p = np.array([np.interp(s, lane.s, lane.xy[:, 0]), np.interp(s, lane.s, lane.xy[:, 1])])
        alive = [v for v in self.vehicles if v.alive]
        if not alive:
            return False
        q = np.array([v.pose[:2] for v in alive]) - p
        reach = (length + np.array([v.size[0] for v in alive])) / 2 + CLEARANCE_M
        return bool((np.hypot(q[:, 0], q[:, 1]) < reach).any())

    def place(self, kind: int, lane: Lane, s: float, driver: Driver, ego: bool = False) -> Vehicle | None:
        """A vehicle at ``s`` on ``lane`` with a route to the world edge, or None where it cannot
        start (a closure, the lane's end, no route; for the ego a route too short for the scene)."""
        size, v_des = driver.size, driver.v_des
        cl = self.closures.get(lane.id)
        if cl is not None and s < cl.s1 + 5:
            return None
        if lane.successors and s > lane.length - size[0] / 2 - 3:
            return None
        route = None
        for _ in range(ROUTE_TRIES):
            route = build_route(self.net, self.closures, self.rng, lane, s, driver.b_comf)
            if route is not None:
                break
        if route is None or route.length < MIN_ROUTE_M:
            return None
        if ego:
            T = self.recorder.num_steps
            need = v_des * T * DT * EGO_ROUTE_SLACK + EGO_ROUTE_EXTRA_M
            if route.length < need:
                v_des = (route.length - EGO_ROUTE_EXTRA_M) / (T * DT * EGO_ROUTE_SLACK)
                if v_des < EGO_MIN_SPEED:
                    return None
        veh = Vehicle(-1, kind, size, v_des, driver.a_max, route, 0.0, 0.0, b_comf=driver.b_comf)
        veh.man_start = [np.nan] * len(route.maneuvers)
        veh.man_len = [0.0] * len(route.maneuvers)
        veh.v = min(v_des, float(route.v_adv[0])) * float(self.rng.uniform(*START_SPEED_FRACTION))
        if route.junctions:
            # Never start too fast to stop comfortably at the first stop line (it may not be ours).
            room = route.junctions[0][2] - 0.3 - size[0] / 2 - S0
            veh.v = min(veh.v, float(np.sqrt(2 * B_COMF * max(room, 0.0))))
        return veh

    def add(self, veh: Vehicle, t: int) -> None:
        """Give a placed vehicle its row and record it at step ``t``."""
        veh.row = self.recorder.new_row(veh.kind, veh.size)
        veh.offset = self.bank.add(veh.route)
        self.vehicles.append(veh)
        veh.pose = vehicle_pose(veh)
        x, y, h = veh.pose
        self.recorder.record(veh.row, t, (x, y), h)

    def record_all(self, t: int) -> None:
        """Record every live vehicle at step ``t``."""
        alive = [v for v in self.vehicles if v.alive]
        for v, pose in zip(alive, vehicle_poses(alive, self.bank), strict=True):
            v.pose = pose
            self.recorder.record(v.row, t, pose[:2], pose[2])

    def place_ego(self, lane: Lane, s: float, speed_factor: float) -> int:
        """Row of the ego placed at ``s`` on ``lane``, or -1 when the spot is taken; its desired
        speed is ``EGO_SPEED`` scaled by the scene's ``speed_factor``."""
        rng = self.rng
        size = draw_size(rng, *EGO_SIZE_M)
        v_des = float(rng.uniform(*EGO_SPEED)) * speed_factor
        veh = self.place(AgentType.VEHICLE, lane, s, Driver(size, v_des, A_MAX_VEHICLE, B_COMF), ego=True)
        if veh is None:
            return -1
        veh.ego = True
        self.add(veh, 0)
        return veh.row


def _place_ego(fleet: _Fleet, arm_lanes: list[Lane], cfg: WorldConfig, speed_factor: float) -> int:
    """The ego: a car well inside the map, heading for a junction when there is one; its row."""
    net, rng = fleet.net, fleet.rng
    ego_row = -1
    for _ in range(EGO_PLACEMENT_TRIES):
        lane = arm_lanes[int(rng.integers(len(arm_lanes)))]
        if lane.junction < 0 and net.junctions and rng.random() < P_EGO_TOWARDS_JUNCTION:
            continue
        s = float(rng.uniform(0, max(lane.length - 30, 1)))
        if lane.junction >= 0:
            s = float(np.clip(lane.length - rng.uniform(*EGO_JUNCTION_DISTANCE_M), 0, lane.length))
        p = np.array([np.interp(s, lane.s, lane.xy[:, 0]), np.interp(s, lane.s, lane.xy[:, 1])])
        if max(abs(p[0]), abs(p[1])) > cfg.ego_half_m:
            continue
        ego_row = fleet.place_ego(lane, s, speed_factor)
        if ego_row >= 0:
            return ego_row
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
        ego_row = fleet.place_ego(lane, s, speed_factor)
        if ego_row >= 0:
            return ego_row
    raise RuntimeError("sim: could not place the ego")


def _place_traffic(
    fleet: _Fleet, arm_lanes: list[Lane], cfg: WorldConfig, n_veh: int, n_cyc: int, speed_factor: float
) -> None:
    """The other vehicles (``n_veh`` with the ego) and ``n_cyc`` cyclists, at random free spots;
    vehicles want their class's desired speed times the scene's ``speed_factor``."""
    net, rng = fleet.net, fleet.rng
    lim = cfg.map_size_m / 2 + cfg.margin_m / 2
    tries = 0
    want = [(AgentType.VEHICLE, n_veh - 1), (AgentType.CYCLIST, n_cyc)]
    for kind, count in want:
        placed = 0
        while placed < count and tries < PLACEMENT_TRIES_PER_AGENT * (n_veh + n_cyc):
            tries += 1
            lane = arm_lanes[int(rng.integers(len(arm_lanes)))]
            if kind == AgentType.CYCLIST and lane.index != net.lanes_per_direction - 1:
                continue
            s = float(rng.uniform(0, lane.length))
            p = np.array([np.interp(s, lane.s, lane.xy[:, 0]), np.interp(s, lane.s, lane.xy[:, 1])])
            if max(abs(p[0]), abs(p[1])) > lim:
                continue
            if kind == AgentType.CYCLIST:
                driver = Driver(CYCLIST_SIZE_M, float(rng.uniform(*CYCLIST_SPEED)), CYCLIST_A_MAX, B_COMF)
            else:
                driver = draw_vehicle(rng, speed_factor)
            if fleet.occupied(lane, s, driver.size[0]):
                continue
            veh = fleet.place(kind, lane, s, driver)
            if veh is not None:
                fleet.add(veh, 0)
                placed += 1


def draw_speed_factor(rng: np.random.Generator, cfg: WorldConfig) -> float:
    """The desired speed factor of a scene's road speed class (``SPEED_CLASS_FACTORS``), drawn with
    ``cfg.speed_class_shares`` from the scene's own child generator ``rng``."""
    k = int(rng.choice(len(SPEED_CLASS_FACTORS), p=np.asarray(cfg.speed_class_shares)))
    return SPEED_CLASS_FACTORS[k]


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
    crowd_rng = rng.spawn(1)[0]  # its own stream: the traffic's draws stay where they were
    closures = {c.lane: c for c in scenery.closures}
    conflicts = junction_conflicts(net)
    heavy = bool(rng.random() < cfg.p_heavy_traffic)
    n_veh = int(rng.integers(cfg.num_vehicles[0], cfg.num_vehicles[1] + 1))
    if heavy:
        n_veh = min(int(n_veh * HEAVY_VEHICLE_FACTOR), cfg.vehicle_capacity)
    n_cyc = int(rng.integers(cfg.num_cyclists[0], cfg.num_cyclists[1] + 1))
    n_ped = int(rng.integers(cfg.num_pedestrians[0], cfg.num_pedestrians[1] + 1))
    recorder = TrackRecorder(T)
    # Parked cars: static vehicles.
    for x, y, yaw, length, width in scenery.parked:
        size = (float(length), float(width), float(rng.uniform(*PARKED_HEIGHT_M)))
        recorder.hold(recorder.new_row(AgentType.VEHICLE, size, True), (x, y), yaw)
    arm_lanes = [ln for ln in net.lanes if ln.kind == "arm"]
    fleet = _Fleet(net, closures, rng, recorder)
    speed_rng, signal_rng, wander_rng = rng.spawn(3)
    speed_factor = draw_speed_factor(speed_rng, cfg)
    signals = build_signals(net, signal_rng, cfg.p_signal)
    ego_row = _place_ego(fleet, arm_lanes, cfg, speed_factor)
    _place_traffic(fleet, arm_lanes, cfg, n_veh, n_cyc, speed_factor)
    peds: list[Pedestrian] = []
    for path, s_path, cross in pedestrian_paths(net, cfg, rng, n_ped):
        row = recorder.new_row(AgentType.PEDESTRIAN, draw_size(rng, *PED_SIZE_M))
        peds.append(Pedestrian(row, path, s_path, float(rng.uniform(*PED_SPEED)), 0.0, cross))
    ego = fleet.vehicles[0]
    drive = ego.route.xy[: int(ego.v_des * T * DT / ROUTE_STEP) + 1]
    extra = crowd(net, cfg, crowd_rng, drive)
    for (path, s_path), speed in zip(extra.walks, extra.walk_speed, strict=True):
        # Crowd walkers never cross or wait: their whole walk is known now (one vector op each
        # instead of a Python step per walker and step).
        row = recorder.new_row(AgentType.PEDESTRIAN, draw_size(crowd_rng, *PED_SIZE_M))
        recorder.record_span(row, *walk_path(path, s_path, speed, T))
    for x, y, h in extra.standing:
        recorder.hold(
            recorder.new_row(AgentType.PEDESTRIAN, draw_size(crowd_rng, *PED_SIZE_M)), (x, y), float(h)
        )
    cw_busy = np.zeros(len(net.crosswalks), dtype=bool)
    holders: dict[int, set[int]] = {c: set() for c in conflicts}
    entries = net.entry_lanes()
    spawn_p = cfg.spawn_rate_hz * DT * (HEAVY_SPAWN_FACTOR if heavy else 1.0)
    prow = recorder.parked_rows()  # parked cars never move
    # The scenery's static agents (parked rows, cones, barriers) stand clear of every lane by
    # construction, so they are no obstacles to search (the validator's overlap test is the net).
    st = scenery.statics
    parked_obs = ParkedCars(
        np.array([recorder.positions[i][0] for i in prow]).reshape(-1, 2),
        np.array([recorder.sizes[i][0] for i in prow]),
        np.array([recorder.sizes[i][1] for i in prow]),
    )
    vehicles = fleet.vehicles
    for t in range(T):
        if t > 0:
            step_vehicles(
                vehicles,
                parked_obs,
                fleet.bank,
                holders,
                conflicts,
                net,
                cw_busy,
                signals,
                t * DT,
                wander_rng,
            )
            fleet.record_all(t)
            for e in entries:
                if rng.random() < spawn_p and not fleet.occupied(e, 0.0, SPAWN_LENGTH_M):
                    veh = fleet.place(AgentType.VEHICLE, e, 0.0, draw_vehicle(rng, speed_factor))
                    if veh is not None:
                        fleet.add(veh, t)
        step_pedestrians(peds, vehicles, t, cw_busy, recorder)
    # Static agents last, so the rows of everything else stay where they were.
    for k in range(len(st)):
        size = (float(st.size[k, 0]), float(st.size[k, 1]), float(st.size[k, 2]))
        recorder.hold(recorder.new_row(int(st.kind[k]), size, True), st.xy[k], float(st.yaw[k]))
    if not recorder.valid[ego_row].all():
        raise RuntimeError("sim: the ego left the world before the scene ended")
    return recorder.tracks(ego_row, heavy, signals)
