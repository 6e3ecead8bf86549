"""Procedural road network of one scene: arms (two-way roads), junctions and the lane graph.

An *arm* is a two-way road with a centreline polyline; it starts at a junction (or the world
edge) and ends at a junction (or the world edge). Lanes run on both sides (right-hand traffic);
connectors join the lanes through a junction. A roundabout is a junction with a one-way,
counter-clockwise ring of ``ring`` lanes between its entry and exit nodes; entry and exit
connectors are circular arcs tangent to both the arm lane and the ring. All coordinates are
world-frame metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bevtraj.geometry import (
    arc_length,
    hermite_curve,
    left_normals,
    resample_uniform,
    signed_curvature,
    tangent_headings,
    wrap_angle,
)
from bevtraj.sim.config import PARKING_WIDTH_M, WorldConfig
from bevtraj.typing import NDArrayF

RING_SPLAY_M = 9.0
"""Radius of the entry / exit arcs of a roundabout."""
RING_SPLIT_M = 1.5
"""Each lane of a roundabout arm splays this far outward at the ring (a splitter island between
them), so a truck's swept path on its entry arc clears the exit arc beside it."""
RING_EXTRA_M = 2.0
"""The ring carriageway is one lane plus this much (room for a truck's off-tracking)."""
STEP_M = 0.5
"""Sampling step of every polyline."""
APPROACH_M = 25.0
"""Straight stretch of every arm next to a junction (crosswalk and stop line live there)."""
CROSSWALK_M = (1.0, 4.0)
"""Crosswalk band, as distance from the junction boundary along the arm."""


@dataclass
class Arm:
    """A two-way road.

    Attributes:
        xy: (M, 2) centreline, sampled every ``STEP_M``.
        start_junction: Junction at the first point, or -1 (world edge).
        end_junction: Junction at the last point, or -1.
    """

    xy: NDArrayF
    start_junction: int
    end_junction: int

    @property
    def length(self) -> float:
        return float(arc_length(self.xy)[-1])


@dataclass
class Junction:
    """A junction: arms start ``radius`` from ``center``.

    Attributes:
        ring_radius: Roundabout ring lane centreline radius (0 for a plain junction).
        ring_width: Roundabout carriageway width (the island is inside ``ring_radius - ring_width / 2``).
    """

    center: NDArrayF
    radius: float
    stop_controlled: bool
    ring_radius: float = 0.0
    ring_width: float = 0.0

    @property
    def is_roundabout(self) -> bool:
        return self.ring_radius > 0


@dataclass
class Lane:
    """One lane (or junction connector) of the lane graph.

    Attributes:
        id: Index in ``RoadNetwork.lanes``.
        xy: (M, 2) centreline; ``s`` (M,) its arc length; ``heading``, ``curvature`` (M,).
        kind: ``"arm"``, ``"connector"`` or ``"ring"`` (a roundabout ring segment, node to node).
        arm: Arm of an arm lane (-1 for connectors).
        forward: Arm lane runs along the arm's centreline direction.
        index: Lane index from the road centre (0 = next to the centre line).
        sigma: (M,) arm-centreline arc length at each sample (arm lanes only).
        junction: Junction a connector crosses, or the junction an arm lane ends at (-1 = world edge).
        turn: ``straight`` / ``left`` / ``right`` for connectors, ``entry`` / ``exit`` for
            roundabout connectors, ``ring`` for ring segments.
        successors: Lanes that continue this one.
    """

    id: int
    xy: NDArrayF
    kind: str
    arm: int = -1
    forward: bool = True
    index: int = 0
    sigma: NDArrayF = field(default_factory=lambda: np.zeros(0))
    junction: int = -1
    turn: str = "straight"
    successors: list[int] = field(default_factory=list)
    s: NDArrayF = field(init=False)
    heading: NDArrayF = field(init=False)
    curvature: NDArrayF = field(init=False)

    def __post_init__(self) -> None:
        self.s = arc_length(self.xy)
        self.heading = tangent_headings(self.xy)
        self.curvature = signed_curvature(self.xy)

    @property
    def length(self) -> float:
        return float(self.s[-1])


@dataclass
class Crosswalk:
    """A zebra crossing over one arm next to a junction.

    Attributes:
        center: (2,) world position; heading: the arm direction there.
        half_along: Half of the band's length along the arm; half_across: half of the road width.
        arm: The arm it crosses.
    """

    center: NDArrayF
    heading: float
    half_along: float
    half_across: float
    arm: int


@dataclass
class RoadNetwork:
    """Arms, junctions, lanes and crosswalks of one scene (see module docstring)."""

    layout: str
    lanes_per_direction: int
    lane_width: float
    road_half: float
    arms: list[Arm]
    junctions: list[Junction]
    lanes: list[Lane]
    crosswalks: list[Crosswalk]

    def arm_lanes(self, arm: int, forward: bool) -> list[Lane]:
        """Lanes of one side of an arm, innermost first."""
        found = [ln for ln in self.lanes if ln.kind == "arm" and ln.arm == arm and ln.forward == forward]
        return sorted(found, key=lambda ln: ln.index)

    def entry_lanes(self) -> list[Lane]:
        """Arm lanes that start at the world edge (vehicles enter there)."""
        out = []
        for ln in self.lanes:
            if ln.kind != "arm":
                continue
            arm = self.arms[ln.arm]
            start_j = arm.start_junction if ln.forward else arm.end_junction
            if start_j < 0:
                out.append(ln)
        return out


def _turtle(
    p0: NDArrayF,
    h0: float,
    rng: np.random.Generator,
    cfg: WorldConfig,
    first: float,
    limit: float,
    straight: bool = False,
) -> NDArrayF:
    """Straight approach, then random arcs/straights until the road leaves the world square.

    A start outside the square (a road entering from beyond the edge) first has to come in: the
    road ends only once it leaves the square after having been inside it.
    """
    pts = [np.asarray(p0, dtype=np.float64)]
    h, turned = h0, 0.0
    p = pts[0].copy()
    entered = bool(np.abs(p).max() <= limit)
    segments: list[tuple[float, float]] = [(first, 0.0)]  # (length, curvature)
    total = 0.0
    while True:
        if not segments:
            piece, turned = _road_piece(rng, cfg, turned)
            segments.append((piece[0], 0.0 if straight else piece[1]))
        length, kappa = segments.pop(0)
        n = max(int(length / 0.25), 1)
        ds = length / n
        for _ in range(n):
            h += kappa * ds
            p = p + ds * np.array([np.cos(h), np.sin(h)])
            pts.append(p)
            total += ds
            outside = max(abs(p[0]), abs(p[1])) > limit
            entered = entered or not outside
            if (entered and outside) or total > 4 * limit:
                return resample_uniform(np.asarray(pts), STEP_M)


def _road_piece(
    rng: np.random.Generator, cfg: WorldConfig, turned: float
) -> tuple[tuple[float, float], float]:
    """One piece of a road beyond its junction approach: a curve (share ``cfg.p_curve``) of 15-70
    degrees with a radius of ``cfg.curve_radius_m``, else a straight of 30-120 m that bends gently
    (radius ``cfg.bend_radius_m``) in ``cfg.p_straight_bend`` of the draws.

    Args:
        rng: The road generator.
        cfg: World configuration.
        turned: Heading change of the road so far (rad); a piece that would take it beyond 100
            degrees bends the other way.

    Returns:
        ((length m, signed curvature 1/m), the road's heading change after the piece).
    """
    if rng.random() < cfg.p_curve:
        radius = rng.uniform(*cfg.curve_radius_m)
        angle = np.deg2rad(rng.uniform(15, 70))
    else:
        length = rng.uniform(30, 120)
        if rng.random() >= cfg.p_straight_bend:
            return (length, 0.0), turned
        radius = rng.uniform(*cfg.bend_radius_m)
        angle = length / radius
    sign = rng.choice([-1.0, 1.0])
    if abs(turned + sign * angle) > np.deg2rad(100):
        sign = -sign
    return (radius * angle, sign / radius), turned + sign * angle


def _exit_distance(p: NDArrayF, d: NDArrayF, half: float) -> float:
    """Distance from ``p`` along unit direction ``d`` to the edge of the square of half side ``half``
    (0 when ``p`` is already outside)."""
    if np.abs(p).max() > half:
        return 0.0
    t = [(np.sign(d[i]) * half - p[i]) / d[i] for i in range(2) if abs(d[i]) > 1e-9]
    return float(min(t))


@dataclass
class _Plan:
    layout: str
    junctions: list[Junction]
    arms: list[Arm]


def _junction_radius(angles: list[float], road_half: float) -> float:
    a = np.sort(np.mod(np.asarray(angles), 2 * np.pi))
    gaps = np.diff(np.concatenate((a, [a[0] + 2 * np.pi])))
    gap = float(np.clip(gaps.min(), np.deg2rad(50), np.pi))
    return road_half / np.tan(gap / 2) + road_half * 0.35 + 2.0


def _plan(
    layout: str, rng: np.random.Generator, cfg: WorldConfig, road_half: float, straight: bool = False
) -> _Plan:
    limit = cfg.world_half_m + 25.0  # past the raster, so road ends never show inside it
    rot = rng.uniform(-np.pi, np.pi)
    jit = np.deg2rad(12)

    def arms_from(j: int, center: NDArrayF, angles: list[float], radius: float) -> list[Arm]:
        out = []
        for a in angles:
            p0 = center + radius * np.array([np.cos(a), np.sin(a)])
            out.append(Arm(_turtle(p0, a, rng, cfg, APPROACH_M, limit, straight), j, -1))
        return out

    if layout == "road":
        side = rot
        p0 = -limit * np.array([np.cos(side), np.sin(side)]) + rng.uniform(-30, 30) * np.array(
            [-np.sin(side), np.cos(side)]
        )
        h0 = side + rng.uniform(-0.3, 0.3)
        xy = _turtle(p0, h0, rng, cfg, rng.uniform(10, 60), limit + 1, straight)
        # p0 lies on a circle, which is inside the square off the axes: extend the road straight
        # back out of the square, so its start (where vehicles appear) never shows in the world.
        back = _exit_distance(p0, -np.array([np.cos(h0), np.sin(h0)]), limit + 1)
        if back > 0:
            reach = back + STEP_M
            along = np.linspace(reach, 0.0, int(np.ceil(reach / STEP_M)) + 1)[:-1, None]
            xy = resample_uniform(
                np.concatenate((p0 - along * np.array([np.cos(h0), np.sin(h0)]), xy)), STEP_M
            )
        return _Plan(layout, [], [Arm(xy, -1, -1)])
    if layout == "roundabout":
        center = rng.uniform(-20, 20, size=2)
        count = int(rng.integers(3, 5))
        ring = float(rng.uniform(*cfg.roundabout_radius_m))
        half_lane = cfg.lane_width_m / 2 + RING_SPLIT_M
        if count == 4 and (np.pi / 2 - 2 * ring_node_angle(ring, half_lane) - np.deg2rad(12)) * ring < 5:
            count = 3  # a small ring has no room between four arms' exits and entries
        jit_rb = np.deg2rad(6 if count == 4 else 12)
        angles = [rot + 2 * np.pi * k / count + rng.uniform(-jit_rb, jit_rb) for k in range(count)]
        radius = _ring_arm_start(ring, half_lane)
        junction = Junction(center, radius, False, ring, cfg.lane_width_m + RING_EXTRA_M)
        return _Plan(layout, [junction], arms_from(0, center, angles, radius))
    if layout in ("t_junction", "cross"):
        center = rng.uniform(-20, 20, size=2)
        base = [0.0, np.pi / 2, np.pi, 3 * np.pi / 2] if layout == "cross" else [0.0, np.pi / 2, np.pi]
        angles = [rot + b + rng.uniform(-jit, jit) for b in base]
        radius = _junction_radius(angles, road_half)
        junction = Junction(center, radius, bool(rng.random() < cfg.p_stop_sign))
        return _Plan(layout, [junction], arms_from(0, center, angles, radius))
    # Two junctions joined by a link road.
    dist = rng.uniform(70, 100)
    u = np.array([np.cos(rot), np.sin(rot)])
    c0 = rng.uniform(-10, 10, size=2)
    centers = [c0 - dist / 2 * u, c0 + dist / 2 * u]
    link_angles = [rot, rot + np.pi]
    junctions, arms, others_all = [], [], []
    for j in range(2):
        others = [link_angles[j] + b + rng.uniform(-jit, jit) for b in (np.pi / 2, np.pi, 3 * np.pi / 2)]
        if rng.random() < 0.5:
            others.pop(int(rng.integers(3)))
        radius = _junction_radius([link_angles[j], *others], road_half)
        junctions.append(Junction(centers[j], radius, bool(rng.random() < cfg.p_stop_sign)))
        others_all.append(others)
    p0 = centers[0] + junctions[0].radius * u
    p1 = centers[1] - junctions[1].radius * u
    arms.append(Arm(hermite_curve(p0, rot, p1, rot, STEP_M), 0, 1))
    for j in range(2):
        arms += arms_from(j, centers[j], others_all[j], junctions[j].radius)
    return _Plan(layout, junctions, arms)


def _ring_arm_start(ring: float, half_lane: float) -> float:
    """Distance from a roundabout's centre where its arms start: there an arc of radius
    ``RING_SPLAY_M`` leaves the arm's lane and touches the ring lane circle tangentially."""
    return float(np.sqrt((ring + RING_SPLAY_M) ** 2 - (half_lane + RING_SPLAY_M) ** 2))


def ring_node_angle(ring: float, half_lane: float) -> float:
    """Angle between an arm and the ring nodes of its entry (+) and exit (-) arcs."""
    return float(np.arctan2(half_lane + RING_SPLAY_M, _ring_arm_start(ring, half_lane)))


def _plan_ok(plan: _Plan, road_half: float, cfg: WorldConfig, lanes: int) -> bool:
    clear = 2 * road_half + 2 * cfg.sidewalk_width_m + 6
    rmin = cfg.curve_radius_m[0]
    if any(arm.length < APPROACH_M for arm in plan.arms):
        return False
    for jn in plan.junctions:
        if jn.is_roundabout:
            # Each ring stretch between an entry and the next exit must be a real piece of road.
            phi = ring_node_angle(jn.ring_radius, cfg.lane_width_m / 2 + RING_SPLIT_M)
            ang = np.sort([np.arctan2(*(arm.xy[0] - jn.center)[::-1]) for arm in plan.arms])
            gaps = np.diff(np.concatenate((ang, [ang[0] + 2 * np.pi])))
            if (gaps - 2 * phi).min() * jn.ring_radius < 4.0:
                return False
    if not plan.junctions and not _hosts_ego(plan.arms[0], lanes, cfg):
        return False
    keep = []
    for arm in plan.arms:
        kappa = np.abs(signed_curvature(arm.xy))
        if len(arm.xy) > 8 and kappa[3:-3].max(initial=0) > 1.05 / rmin:
            return False
        mask = np.ones(len(arm.xy), dtype=bool)
        for jn in plan.junctions:
            mask &= np.linalg.norm(arm.xy - jn.center, axis=1) > jn.radius + 20
        keep.append(arm.xy[mask][::4])
    for i in range(len(keep)):
        for j in range(i + 1, len(keep)):
            if len(keep[i]) and len(keep[j]):
                d = np.linalg.norm(keep[i][:, None] - keep[j][None], axis=-1)
                if d.min() < clear:
                    return False
    for a, arm in enumerate(plan.arms):
        for j, junction in enumerate(plan.junctions):
            if j in (arm.start_junction, arm.end_junction):
                continue
            if np.linalg.norm(arm.xy - junction.center, axis=1).min() < junction.radius + road_half + clear:
                return False
        del a
    return True


def _hosts_ego(arm: Arm, lanes: int, cfg: WorldConfig) -> bool:
    """Whether a lone road has a lane point in the ego square with road enough ahead for the scene."""
    sigma = arc_length(arm.xy)
    normal = left_normals(arm.xy)
    need = cfg.ego_route_min_m - 5.0  # slack: lanes are a little longer or shorter than the centreline
    for k in range(lanes):
        for forward in (True, False):
            off = (k + 0.5) * cfg.lane_width_m * (-1.0 if forward else 1.0)
            inside = np.abs(arm.xy + off * normal).max(axis=1) <= cfg.ego_half_m
            ahead = sigma[-1] - sigma if forward else sigma
            if (inside & (ahead >= need)).any():
                return True
    return False


def _lanes_of_arm(arm_id: int, arm: Arm, n: int, width: float, split_start: bool = False) -> list[Lane]:
    sigma = arc_length(arm.xy)
    normal = left_normals(arm.xy)
    # Splay out (smoothly, over the straight approach) towards a roundabout at the arm's start.
    u = np.clip(1.0 - sigma / APPROACH_M, 0.0, 1.0)
    split = RING_SPLIT_M * u * u * (3 - 2 * u) if split_start else np.zeros_like(sigma)
    lanes = []
    for forward in (True, False):
        for k in range(n):
            sign = -1.0 if forward else 1.0
            off = sign * ((k + 0.5) * width + split)
            xy = arm.xy + off[:, None] * normal
            sg = sigma
            if not forward:
                xy, sg = xy[::-1].copy(), sigma[::-1].copy()
            end_j = arm.end_junction if forward else arm.start_junction
            lanes.append(Lane(-1, xy, "arm", arm_id, forward, k, sg, end_j))
    return lanes


def _connectors(net_lanes: list[Lane], arms: list[Arm], j: int, n: int) -> list[Lane]:
    incoming = [ln for ln in net_lanes if ln.kind == "arm" and ln.junction == j]
    outgoing = []
    for ln in net_lanes:
        if ln.kind != "arm":
            continue
        arm = arms[ln.arm]
        if (arm.start_junction if ln.forward else arm.end_junction) == j:
            outgoing.append(ln)
    out: list[Lane] = []
    for a in incoming:
        for b in outgoing:
            if a.arm == b.arm:
                continue
            turn = float(wrap_angle(np.asarray(b.heading[0] - a.heading[-1])))
            if abs(turn) > np.deg2rad(150):
                continue
            if abs(turn) < np.deg2rad(35):
                kind, ok = "straight", a.index == b.index
            elif turn > 0:
                kind, ok = "left", a.index == 0 and b.index == 0
            else:
                kind, ok = "right", a.index == n - 1 and b.index == n - 1
            if ok:
                xy = hermite_curve(a.xy[-1], float(a.heading[-1]), b.xy[0], float(b.heading[0]), STEP_M)
                conn = Lane(-1, xy, "connector", -1, True, a.index, junction=j, turn=kind)
                conn.successors = [b.id]
                a.successors.append(-len(out) - 1)  # patched to the real id below
                out.append(conn)
    return out


def _arc(center: NDArrayF, radius: float, a0: float, a1: float) -> NDArrayF:
    """Points of a circular arc from angle ``a0`` to ``a1`` (either direction), resampled."""
    n = max(int(abs(a1 - a0) * radius / 0.1), 8)
    t = np.linspace(a0, a1, n + 1)
    return resample_uniform(center + radius * np.stack((np.cos(t), np.sin(t)), axis=1), STEP_M)


def _ring_lanes(lanes: list[Lane], j: int, jn: Junction) -> list[Lane]:
    """Entry / exit arcs and ring segments of roundabout ``j``; ids continue after ``lanes``.

    Entry arcs turn right off an incoming arm lane and touch the ring tangentially at its entry
    node; exit arcs leave the ring at an exit node and turn right onto an outgoing arm lane.
    """
    o, ring = jn.center, jn.ring_radius
    base = len(lanes)
    out: list[Lane] = []
    nodes: list[tuple[float, str, int]] = []  # ring angle, entry / exit, connector index in out
    for ln in lanes:
        if ln.kind != "arm":
            continue
        incoming = ln.junction == j
        if not incoming and np.linalg.norm(ln.xy[0] - o) > jn.radius + 5:
            continue  # an arm lane neither entering nor leaving this roundabout
        p = ln.xy[-1] if incoming else ln.xy[0]
        h = float(ln.heading[-1] if incoming else ln.heading[0])
        c = p + RING_SPLAY_M * np.array([np.sin(h), -np.cos(h)])  # centre of the right turn
        u = (c - o) / np.linalg.norm(c - o)
        touch = o + ring * u
        ap = float(np.arctan2(*(p - c)[::-1]))
        at = float(np.arctan2(*(touch - c)[::-1]))
        # Both arcs run clockwise around c (right turns): entry p -> touch, exit touch -> p.
        if incoming:
            at = ap - float(np.mod(ap - at, 2 * np.pi))
            conn = Lane(-1, _arc(c, RING_SPLAY_M, ap, at), "connector", -1, True, 0, junction=j, turn="entry")
            ln.successors.append(base + len(out))
        else:
            ap = at - float(np.mod(at - ap, 2 * np.pi))
            conn = Lane(-1, _arc(c, RING_SPLAY_M, at, ap), "connector", -1, True, 0, junction=j, turn="exit")
            conn.successors = [ln.id]
        nodes.append((float(np.arctan2(u[1], u[0])), conn.turn, len(out)))
        out.append(conn)
    nodes.sort()
    first_seg = base + len(out)
    k = len(nodes)
    for i in range(k):
        a0, a1 = nodes[i][0], nodes[(i + 1) % k][0]
        a1 = a0 + float(np.mod(a1 - a0, 2 * np.pi))
        seg = Lane(-1, _arc(o, ring, a0, a1), "ring", -1, True, 0, junction=j, turn="ring")
        nxt = first_seg + (i + 1) % k
        end_kind, end_conn = nodes[(i + 1) % k][1], nodes[(i + 1) % k][2]
        seg.successors = [base + end_conn, nxt] if end_kind == "exit" else [nxt]
        if nodes[i][1] == "entry":
            out[nodes[i][2]].successors = [first_seg + i]
        out.append(seg)
    for i, ln in enumerate(out):
        ln.id = base + i
    return out


def _draw_layout(rng: np.random.Generator, cfg: WorldConfig) -> str:
    """The scene's layout; a roundabout replaces a single-junction draw with the probability that
    makes ``cfg.p_roundabout`` of all scenes roundabouts. Its coin comes from a spawned child
    generator, so the other layouts' seeds keep their exact roads."""
    others = [name for name in cfg.layouts if name != "roundabout"]
    if not others:
        return "roundabout"
    layout = str(rng.choice(others))
    if "roundabout" not in cfg.layouts:
        return layout
    single = [name for name in others if name in ("t_junction", "cross")]
    share = cfg.p_roundabout * len(others) / len(single) if single else cfg.p_roundabout
    coin = float(rng.spawn(1)[0].random())
    if (layout in single or not single) and coin < min(share, 1.0):
        return "roundabout"
    return layout


def build_network(rng: np.random.Generator, cfg: WorldConfig) -> RoadNetwork:
    """Draw a layout and lane count, and build a valid network (retries bad geometry).

    Args:
        rng: The scene's road generator.
        cfg: World configuration.

    Returns:
        The road network.
    """
    n = int(rng.integers(cfg.lanes_per_direction[0], cfg.lanes_per_direction[1] + 1))
    width = cfg.lane_width_m
    layout = _draw_layout(rng, cfg)
    if layout == "roundabout":
        n = 1  # one lane per direction: every lane enters and leaves the one-lane ring
    road_half = n * width + PARKING_WIDTH_M
    plan = None
    for _attempt in range(40):
        cand = _plan(layout, rng, cfg, road_half)
        if _plan_ok(cand, road_half, cfg, n):
            plan = cand
            break
    if plan is None:
        # Straight arms (almost) always fit: fall back to the same layout with no curves.
        for _attempt in range(40):
            plan = _plan(layout, rng, cfg, road_half, straight=True)
            if _plan_ok(plan, road_half, cfg, n):
                break
        else:
            raise RuntimeError(f"sim: no valid {layout!r} road network in 80 draws")
    assert plan is not None
    lanes: list[Lane] = []
    for a, arm in enumerate(plan.arms):
        split = arm.start_junction >= 0 and plan.junctions[arm.start_junction].is_roundabout
        lanes += _lanes_of_arm(a, arm, n, width, split)
    for i, ln in enumerate(lanes):
        ln.id = i
    for j in range(len(plan.junctions)):
        if plan.junctions[j].is_roundabout:
            lanes += _ring_lanes(lanes, j, plan.junctions[j])
            continue
        conns = _connectors(lanes, plan.arms, j, n)
        base = len(lanes)
        for k, c in enumerate(conns):
            c.id = base + k
        for ln in lanes:
            ln.successors = [base + (-s - 1) if s < 0 else s for s in ln.successors]
        lanes += conns
    crosswalks = []
    for a, arm in enumerate(plan.arms):
        sigma = arc_length(arm.xy)
        for at_start, jn in ((True, arm.start_junction), (False, arm.end_junction)):
            if jn < 0:
                continue
            mid = 0.5 * sum(CROSSWALK_M)
            sg = mid if at_start else sigma[-1] - mid
            k = int(np.clip(np.searchsorted(sigma, sg), 0, len(sigma) - 1))
            crosswalks.append(
                Crosswalk(
                    arm.xy[k].copy(),
                    float(tangent_headings(arm.xy)[k]),
                    0.5 * (CROSSWALK_M[1] - CROSSWALK_M[0]),
                    road_half,
                    a,
                )
            )
    return RoadNetwork(layout, n, width, road_half, plan.arms, plan.junctions, lanes, crosswalks)
