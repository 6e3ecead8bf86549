"""Pedestrians: sidewalk walks, some crossing at a crosswalk once every vehicle bound for it can stop."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevtraj.conventions import DT
from bevtraj.geometry import arc_length, left_normals, resample_uniform
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.parameters import (
    P_PED_CROSSES,
    PED_CROSSING_WALK_M,
    PED_PATH_STEP_M,
    PED_SIDEWALK_WALK_M,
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
        k = int(np.clip(np.searchsorted(p.s_path, p.s) - 1, 0, len(p.path) - 2))
        f = (p.s - p.s_path[k]) / max(p.s_path[k + 1] - p.s_path[k], 1e-9)
        xy = p.path[k] * (1 - f) + p.path[k + 1] * f
        d = p.path[k + 1] - p.path[k]
        recorder.record(p.row, t, xy, float(np.arctan2(d[1], d[0])))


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
