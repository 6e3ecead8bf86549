"""Junction rules: which connectors conflict, traffic lights, reservations (stop / signal / yield)
granted nearest-first, and roundabout entry by gap acceptance against the ring traffic."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from bevtraj.geometry import wrap_angle
from bevtraj.sim.parameters import (
    B_COMF,
    RING_HEADWAY,
    SIGNAL_ALL_RED_S,
    SIGNAL_AMBER_S,
    SIGNAL_GREEN_S,
    SIGNAL_STOP_DECEL,
    VEHICLE_CLASSES,
)
from bevtraj.sim.roads import RoadNetwork
from bevtraj.typing import NDArrayF, NDArrayI

if TYPE_CHECKING:
    from bevtraj.sim.traffic.vehicles import Vehicle


def junction_conflicts(net: RoadNetwork) -> dict[int, set[int]]:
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
    half_l, half_w = VEHICLE_CLASSES["truck"][1][1] / 2, VEHICLE_CLASSES["truck"][2][1] / 2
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


@dataclass(frozen=True)
class Signal:
    """A fixed-time traffic light: phase 0 green, amber, all red, then phase 1 green, amber, all red.

    Attributes:
        green: Green time of each phase (s).
        offset: Time into the cycle at step 0 (s).
    """

    green: tuple[float, float]
    offset: float

    def state(self, phase: int, t_s: float) -> str:
        """``"green"``, ``"amber"`` or ``"red"`` for the arms of ``phase`` at scene time ``t_s``."""
        block = SIGNAL_AMBER_S + SIGNAL_ALL_RED_S
        cycle = self.green[0] + self.green[1] + 2 * block
        u = (t_s + self.offset) % cycle
        if phase == 1:
            u = (u - self.green[0] - block) % cycle
        g = self.green[phase]
        return "green" if u < g else "amber" if u < g + SIGNAL_AMBER_S else "red"


@dataclass(frozen=True)
class Signals:
    """The traffic lights of a scene: per signalised junction its light, and for each of its
    connectors the phase of the arm it comes from."""

    lights: dict[int, Signal]
    phase: dict[int, int]

    def state(self, conn: int, junction: int, t_s: float) -> str:
        """Light for connector ``conn`` of ``junction`` at ``t_s`` (``"green"`` where unsignalised)."""
        light = self.lights.get(junction)
        return "green" if light is None else light.state(self.phase[conn], t_s)


NO_SIGNALS = Signals({}, {})


def build_signals(net: RoadNetwork, rng: np.random.Generator, p_signal: float) -> Signals:
    """Traffic lights at a share ``p_signal`` of the junctions that are neither roundabouts nor
    stop-controlled.

    An arm belongs to phase 0 when its direction away from the junction lies within 45 degrees of
    the first arm's axis (either way along it), else to phase 1.

    Args:
        net: The road network.
        rng: The scene's signal generator (its own stream).
        p_signal: Share of the eligible junctions with lights.

    Returns:
        The lights and each signalised connector's phase.
    """
    lights: dict[int, Signal] = {}
    for j, jn in enumerate(net.junctions):
        if jn.is_roundabout or jn.stop_controlled:
            continue
        green = (float(rng.uniform(*SIGNAL_GREEN_S)), float(rng.uniform(*SIGNAL_GREEN_S)))
        offset = float(rng.uniform(0, 1e3))
        if rng.random() < p_signal:
            lights[j] = Signal(green, offset)
    phase: dict[int, int] = {}
    axis: dict[int, float] = {}
    for ln in net.lanes:
        if ln.kind != "arm" or ln.junction not in lights:
            continue
        away = float(ln.heading[-1]) + np.pi  # the arm's direction away from the junction
        a0 = axis.setdefault(ln.junction, away)
        ph = int(abs(float(wrap_angle(np.asarray(2 * (away - a0))))) > np.pi / 2)
        for c in ln.successors:
            phase[c] = ph
    return Signals(lights, phase)


def can_stop(v: Vehicle, dist_in: float, decel: float = SIGNAL_STOP_DECEL) -> bool:
    """Whether ``v`` can stop at the line ``dist_in`` ahead of its front braking at ``decel``
    after a 0.4 s reaction (1 m slack)."""
    return dist_in - 1.3 - 0.4 * v.v >= v.v**2 / (2 * decel)


def grant_junctions(
    live: list[Vehicle],
    lead_gap: NDArrayF,
    leader: NDArrayI,
    holders: dict[int, set[int]],
    conflicts: dict[int, set[int]],
    net: RoadNetwork,
    signals: Signals = NO_SIGNALS,
    t_s: float = 0.0,
) -> None:
    """Junction reservations, nearest-first, only for the first vehicle of each queue.

    A vehicle past its granted connector releases it; one close enough to stop at its next stop
    line is granted the connector when no conflicting connector is held, a stop sign has been
    stopped at, its light (``signals`` at scene time ``t_s``) is green (or amber and it cannot stop,
    see ``can_stop``), and (at a roundabout entry) the ring traffic leaves a gap. A light that is
    no longer green takes the grant back from a vehicle that has not reached the line and can stop
    there, or that waits behind one without a grant. ``lead_gap`` / ``leader`` are each live
    vehicle's gap to its leader and the leader's obstacle index; ``holders`` maps every connector
    to the vehicles (ids) holding it.
    """
    n_live = len(live)
    order = np.argsort([next_junction_dist(v) for v in live])
    for i in order:
        v = live[i]
        nxt = next_junction(v)
        if v.granted >= 0:
            jinfo = [j for j in v.route.junctions if j[0] == v.granted]
            if jinfo and v.s - v.size[0] / 2 > jinfo[0][3] + 0.5:
                holders[v.granted].discard(id(v))
                v.granted, v.stop_done = -1, False
        if nxt is None:
            continue
        conn, junc, s_in, _s_out = nxt
        dist_in = s_in - (v.s + v.size[0] / 2)
        light = signals.state(conn, junc, t_s)
        if v.granted == conn and light != "green" and dist_in > 0:
            ahead = int(leader[i])
            blocked = lead_gap[i] < dist_in - 0.5 and not (ahead < n_live and live[ahead].granted >= 0)
            if blocked or can_stop(v, dist_in):
                holders[conn].discard(id(v))
                v.granted = -1
        if v.granted >= 0:
            continue
        if light == "red" or (light == "amber" and can_stop(v, dist_in)):
            continue
        if dist_in > max(v.v**2 / (2 * B_COMF), 0) + 12:
            continue
        if lead_gap[i] < dist_in - 0.5:
            ahead = int(leader[i])
            if not (ahead < n_live and live[ahead].granted >= 0 and same_junction(live[ahead], junc)):
                continue
        if net.junctions[junc].stop_controlled and not v.stop_done:
            if v.v < 0.3 and dist_in < 4.0:
                v.stop_done = True
            else:
                continue
        if any(holders[c] for c in conflicts[conn]):
            continue
        if net.lanes[conn].turn == "entry" and not ring_clear(v, _s_out, live):
            continue
        v.granted = conn
        holders[conn].add(id(v))


def ring_clear(v: Vehicle, s_node: float, live: list[Vehicle]) -> bool:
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
        entry = next((j for j in u.route.junctions if is_ring_entry(j, u)), None)
        committed = entry is None or u.granted == entry[0] or u.s + u.size[0] / 2 > entry[2] + 0.2
        if not committed:
            continue
        d = at[0] - u.s  # centre of u to the node along u's route
        reach = max(u.v, 4.0) * (t_me + RING_HEADWAY) + u.size[0] / 2
        if -(u.size[0] / 2 + v.size[0] / 2 + 2.5) < d < reach:
            return False
    return True


def ring_mergers(live: list[Vehicle]) -> dict[int, list[tuple[Vehicle, float]]]:
    """Vehicles between their roundabout yield line and the end of their merge, by ring node:
    ring traffic treats each as a leader at its distance to the node (its arc is off their path,
    so the path-based leader search would not see it before the merge)."""
    out: dict[int, list[tuple[Vehicle, float]]] = {}
    for e in live:
        for conn, _junc, s_in, s_node in e.route.junctions:
            if not is_ring_entry((conn, _junc, s_in, s_node), e):
                continue
            half = e.size[0] / 2
            if (e.granted == conn or e.s + half > s_in) and e.s - half < s_node + 2.0:
                node = next(k for k, s in e.route.ring_nodes if abs(s - s_node) < 1e-6)
                out.setdefault(node, []).append((e, s_node))
    return out


def is_ring_entry(j: tuple[int, int, float, float], u: Vehicle) -> bool:
    """Whether junction crossing ``j`` of ``u``'s route is a roundabout entry (it ends on a ring node)."""
    return any(abs(s - j[3]) < 1e-6 for _, s in u.route.ring_nodes)


def next_junction(v: Vehicle) -> tuple[int, int, float, float] | None:
    """The first junction crossing whose connector the vehicle has not fully left."""
    rear = v.s - v.size[0] / 2
    for j in v.route.junctions:
        if rear <= j[3] + 0.5:
            return j
    return None


def next_junction_dist(v: Vehicle) -> float:
    j = next_junction(v)
    return np.inf if j is None else j[2] - (v.s + v.size[0] / 2)


def same_junction(v: Vehicle, junc: int) -> bool:
    return any(j[0] == v.granted and j[1] == junc for j in v.route.junctions)
