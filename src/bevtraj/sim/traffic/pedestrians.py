"""Pedestrians: sidewalk walks, some crossing at a crosswalk once every vehicle bound for it can stop."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevtraj.conventions import DT
from bevtraj.geometry import arc_length, left_normals, resample_uniform
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.parameters import (
    CROWD_BUSY_FACTOR,
    CROWD_JUNCTION_CLEAR_M,
    CROWD_MAX,
    CROWD_NEAR_CROSSWALK,
    CROWD_SIGMA,
    CROWD_WALK_M,
    P_CROWD_GROUP,
    P_CROWD_ON_EGO_PATH,
    P_CROWD_STANDING,
    P_PED_CROSSES,
    PED_CROSSING_WALK_M,
    PED_PATH_STEP_M,
    PED_SIDEWALK_WALK_M,
    PED_SPEED,
    PED_YIELD_DECEL,
)
from bevtraj.sim.roads import RoadNetwork
from bevtraj.sim.traffic.recorder import TrackRecorder
from bevtraj.sim.traffic.vehicles import Vehicle
from bevtraj.typing import NDArrayB, NDArrayF


@dataclass
class Pedestrian:
    row: int
    path: NDArrayF
    s_path: NDArrayF
    speed: float
    s: float
    cross: tuple[int, float, float] | None  # crosswalk id, path s in, path s out
    crossing: bool = False
    pause_until: int = -1
    alive: bool = True


def pedestrian_paths(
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
        if j_end and rng.random() < P_PED_CROSSES:
            _j, at = j_end[int(rng.integers(len(j_end)))]
            mid = 2.5 if at == 0.0 else sig[-1] - 2.5
            walk = float(rng.uniform(*PED_CROSSING_WALK_M))
            far = mid + walk if at == 0.0 else mid - walk
            k_far, k_mid = int(np.argmin(np.abs(sig - far))), int(np.argmin(np.abs(sig - mid)))
            first = line[k_far : k_mid : (-1 if k_far > k_mid else 1)]
            other = arm.xy - off * nrm
            back = other[k_mid : k_far : (1 if k_far > k_mid else -1)]
            across = np.linspace(line[k_mid], other[k_mid], 12)
            path = resample_uniform(np.concatenate((first, across, back)), PED_PATH_STEP_M)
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
            length = float(rng.uniform(*PED_SIDEWALK_WALK_M))
            k1 = int(np.clip(k0 + rng.choice([-1, 1]) * int(length / 0.5), 0, len(sig) - 1))
            if abs(k1 - k0) < 10:
                continue
            seg = line[k0 : k1 : (1 if k1 > k0 else -1)]
            if np.abs(seg).max() > lim + 40:
                continue
            path = resample_uniform(seg, PED_PATH_STEP_M)
            out.append((path, arc_length(path), None))
    return out


def step_pedestrians(
    peds: list[Pedestrian], vehicles: list[Vehicle], t: int, cw_busy: NDArrayB, recorder: TrackRecorder
) -> None:
    """Walk every pedestrian one step (waiting at a crosswalk until it is clear) and record it;
    ``cw_busy`` (crosswalks) is set where a pedestrian is crossing."""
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
                if crosswalk_clear(p.cross[0], vehicles):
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
        k = min(max(int(np.searchsorted(p.s_path, p.s)) - 1, 0), len(p.path) - 2)
        f = (p.s - p.s_path[k]) / max(p.s_path[k + 1] - p.s_path[k], 1e-9)
        xy = p.path[k] * (1 - f) + p.path[k + 1] * f
        d = p.path[k + 1] - p.path[k]
        recorder.record(p.row, t, xy, float(np.arctan2(d[1], d[0])))


def walk_path(path: NDArrayF, s_path: NDArrayF, speed: float, num_steps: int) -> tuple[NDArrayF, NDArrayF]:
    """Poses of a walker that never stops or crosses, as :func:`step_pedestrians` moves one, for all
    steps at once: (n, 2) positions and (n,) headings for steps 0 .. n - 1 until it reaches the end
    of ``path`` (M, 2) with arc length ``s_path`` (M,)."""
    s = speed * DT * np.arange(num_steps)
    s = s[s < s_path[-1]]
    k = np.clip(np.searchsorted(s_path, s) - 1, 0, len(path) - 2)
    f = (s - s_path[k]) / np.maximum(s_path[k + 1] - s_path[k], 1e-9)
    xy = path[k] * (1 - f)[:, None] + path[k + 1] * f[:, None]
    d = path[k + 1] - path[k]
    return xy, np.arctan2(d[:, 1], d[:, 0])


def crosswalk_clear(ci: int, vehicles: list[Vehicle]) -> bool:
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
            if s_in - front < v.v**2 / (2 * PED_YIELD_DECEL) + 4 + 2 * v.v:
                return False
    return True


@dataclass
class Crowd:
    """A scene's extra pedestrians (see :func:`crowd`).

    Attributes:
        walks: Sidewalk walks (path (M, 2), its arc length (M,)), group members on parallel lines.
        walk_speed: Speed of each walk (group members share one).
        standing: (S, 3) x, y, heading of the standing pedestrians.
    """

    walks: list[tuple[NDArrayF, NDArrayF]]
    walk_speed: list[float]
    standing: NDArrayF


def crowd(net: RoadNetwork, cfg: WorldConfig, rng: np.random.Generator, busy: NDArrayF) -> Crowd:
    """The scene's crowd: a log-normal number of pedestrians around ``cfg.crowd_median`` (times
    ``CROWD_BUSY_FACTOR`` in a crowded scene), walking along sidewalks alone or in groups of two or
    three, or standing (chatting in clusters, waiting near crosswalks), a share of them along the
    ego's drive. Nobody crosses, so the traffic is unchanged.

    Args:
        net: Road network.
        cfg: World configuration.
        rng: The crowd's own generator.
        busy: (M, 2) points of the ego's drive (the street the crowd gathers on).

    Returns:
        The crowd.
    """
    count = 0
    crowded = bool(rng.random() < cfg.p_crowded)
    if cfg.crowd_median > 0:
        scale = cfg.crowd_median * (CROWD_BUSY_FACTOR if crowded else 1.0)
        count = min(round(float(scale * np.exp(CROWD_SIGMA * rng.standard_normal()))), CROWD_MAX)
    walks: list[tuple[NDArrayF, NDArrayF]] = []
    speeds: list[float] = []
    standing: list[tuple[float, float, float]] = []
    rh, sw = net.road_half, cfg.sidewalk_width_m
    lim = cfg.map_size_m / 2 + 20.0
    spread = max(sw / 2 - 0.4, 0.0)  # lateral room either side of the sidewalk's middle
    points = [arm.xy for arm in net.arms]
    owner = np.concatenate([np.full(len(p), a) for a, p in enumerate(points)])
    index = np.concatenate([np.arange(len(p)) for p in points])
    flat = np.concatenate(points)
    placed = 0
    for _ in range(count * 4):
        if placed >= count:
            break
        if len(busy) and rng.random() < P_CROWD_ON_EGO_PATH:
            q = busy[int(rng.integers(len(busy)))]
            near = int(np.argmin(np.sum((flat - q) ** 2, axis=1)))
            a, k0 = int(owner[near]), int(index[near])
        else:
            a = int(rng.integers(len(net.arms)))
            k0 = int(rng.integers(len(points[a])))
        arm = net.arms[a]
        sig = arc_length(arm.xy)
        nrm = left_normals(arm.xy)
        # Off the junction corners (another road's ground): the sidewalk between them.
        k_lo = int(np.searchsorted(sig, CROWD_JUNCTION_CLEAR_M)) if arm.start_junction >= 0 else 0
        k_hi = len(sig) - 1
        if arm.end_junction >= 0:
            k_hi = int(np.searchsorted(sig, sig[-1] - CROWD_JUNCTION_CLEAR_M)) - 1
        if k_hi - k_lo < 20:
            continue
        k0 = min(max(k0, k_lo), k_hi)
        side = float(rng.choice([-1.0, 1.0]))
        size = int(rng.integers(2, 4)) if rng.random() < P_CROWD_GROUP else 1
        size = min(size, count - placed)
        if rng.random() < P_CROWD_STANDING:
            got = _stand(net, arm.xy, sig, nrm, side, size, spread, rng, lim, (k0, k_lo, k_hi))
            standing += got
            placed += len(got)
            continue
        k1 = int(np.clip(k0 + rng.choice([-1, 1]) * int(rng.uniform(*CROWD_WALK_M) / 0.5), k_lo, k_hi))
        if abs(k1 - k0) < 20:
            continue
        speed = float(rng.uniform(*PED_SPEED))
        lanes = np.linspace(-1, 1, size) * min(0.33 * (size - 1), spread) if size > 1 else [0.0]
        mid = float(rng.uniform(-spread, spread)) * (1 - 0.5 * (size > 1))
        for j, d in enumerate(lanes):
            off = side * (rh + sw / 2 + float(np.clip(mid + d, -spread, spread)))
            seg = (arm.xy + off * nrm)[k0 : k1 : (1 if k1 > k0 else -1)]
            if np.abs(seg).max() > lim + 40:
                break
            path = resample_uniform(seg, PED_PATH_STEP_M)
            # Group members walk side by side, a little staggered along the path.
            path = path[min(j, len(path) - 2) :]
            walks.append((path, arc_length(path)))
            speeds.append(speed)
            placed += 1
    return Crowd(walks, speeds, np.asarray(standing, dtype=np.float64).reshape(-1, 3))


def _stand(
    net: RoadNetwork,
    xy: NDArrayF,
    sig: NDArrayF,
    nrm: NDArrayF,
    side: float,
    size: int,
    spread: float,
    rng: np.random.Generator,
    lim: float,
    at: tuple[int, int, int],
) -> list[tuple[float, float, float]]:
    """A cluster of ``size`` standing pedestrians on one side of an arm: near one of its crosswalks
    (waiting) or at its sample ``at[0]``, within samples ``at[1]`` .. ``at[2]``, facing the
    cluster's middle; (x, y, heading) each."""
    rh, sw = net.road_half, 2 * (spread + 0.4)
    k, k_lo, k_hi = at
    walks = [c for c in net.crosswalks if np.linalg.norm(xy - c.center, axis=1).min() < 1.0]
    if walks and rng.random() < CROWD_NEAR_CROSSWALK:
        c = walks[int(rng.integers(len(walks)))]
        kc = int(np.argmin(np.linalg.norm(xy - c.center, axis=1)))
        step = float(np.median(np.diff(sig))) if len(sig) > 1 else 1.0
        along = (c.half_along + float(rng.uniform(0.5, 2.5))) * float(rng.choice([-1.0, 1.0]))
        k = int(np.clip(kc + round(along / max(step, 1e-6)), k_lo, k_hi))
    mid = xy[k] + side * (rh + sw / 2 + float(rng.uniform(-spread, spread)) * 0.5) * nrm[k]
    if np.abs(mid).max() > lim:
        return []
    out = []
    base = float(rng.uniform(-np.pi, np.pi))
    for j in range(size):
        ang = base + 2 * np.pi * j / size
        r = 0.0 if size == 1 else 0.45
        q = mid + r * np.array([np.cos(ang), np.sin(ang)])
        # Keep them on the sidewalk: clamp the offset across the arm.
        across = float((q - xy[k]) @ nrm[k]) * side
        q = q + side * (np.clip(across, rh + 0.35, rh + sw - 0.35) - across) * nrm[k]
        facing = float(np.arctan2(*(mid - q)[::-1])) if size > 1 else float(rng.uniform(-np.pi, np.pi))
        out.append((float(q[0]), float(q[1]), facing))
    return out
