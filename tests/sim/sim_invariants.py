"""Invariants every generated sim world must satisfy, as functions returning the violations found
(empty list = fine), shared by the traffic tests and by ad-hoc seed scans."""

from __future__ import annotations

import numpy as np

from bevtraj.conventions import DT, AgentType
from bevtraj.sim.world import World


def corners(xy: np.ndarray, yaw: np.ndarray, size: np.ndarray, shrink: float) -> np.ndarray:
    """(N, 4, 2) corners of boxes at ``xy`` (N, 2) with ``yaw`` (N,) and ``size`` (N, >=2), shrunk."""
    c, s = np.cos(yaw), np.sin(yaw)
    hl, hw = size[:, 0] / 2 - shrink, size[:, 1] / 2 - shrink
    loc = np.stack(
        (np.stack((hl, hw), 1), np.stack((hl, -hw), 1), np.stack((-hl, -hw), 1), np.stack((-hl, hw), 1)), 1
    )
    x = xy[:, None, 0] + c[:, None] * loc[..., 0] - s[:, None] * loc[..., 1]
    y = xy[:, None, 1] + s[:, None] * loc[..., 0] + c[:, None] * loc[..., 1]
    return np.stack((x, y), -1)


def overlaps(box_corners: np.ndarray) -> np.ndarray:
    """(N, N) separating-axis test of convex quadrilaterals (N, 4, 2); diagonal False."""
    edges = np.roll(box_corners, -1, axis=1) - box_corners
    axes = np.stack((-edges[..., 1], edges[..., 0]), -1)[:, :2]  # two axes per box (N, 2, 2)
    proj = np.einsum("akd,bcd->abkc", axes, box_corners)  # axes of a, corners of b -> (a, b, k, 4)
    own = np.einsum("akd,acd->akc", axes, box_corners)  # (a, k, 4)
    lo_o, hi_o = own.min(-1), own.max(-1)
    lo_b, hi_b = proj.min(-1), proj.max(-1)
    s = ((hi_b < lo_o[:, None]) | (lo_b > hi_o[:, None])).any(-1)  # (a, b)
    hit = ~(s | s.T)
    np.fill_diagonal(hit, False)
    return hit


def _moving(w: World) -> np.ndarray:
    tr = w.tracks
    return np.flatnonzero(np.isin(tr.types, [AgentType.VEHICLE, AgentType.CYCLIST]) & ~tr.parked)


def overlap_problems(w: World) -> list[str]:
    """Vehicle / cyclist / static object (OTHER: cones, barriers) boxes, parked ones included,
    that intersect at some step."""
    tr = w.tracks
    veh = np.flatnonzero(np.isin(tr.types, [AgentType.VEHICLE, AgentType.CYCLIST, AgentType.OTHER]))
    out = []
    for t in range(tr.valid.shape[1]):
        rows = veh[tr.valid[veh, t]]
        hit = overlaps(corners(tr.positions[rows, t], tr.headings[rows, t], tr.sizes[rows], 0.05))
        if hit.any():
            out.append(f"seed {w.seed} step {t}: agents {rows[np.argwhere(hit)[0]]} overlap")
    return out


def off_road_problems(w: World) -> list[str]:
    """Moving vehicles whose (slightly shrunk) box leaves the drivable area inside the world raster."""
    tr = w.tracks
    out = []
    for a in _moving(w):
        steps = np.flatnonzero(tr.valid[a])
        c = corners(tr.positions[a, steps], tr.headings[a, steps], np.tile(tr.sizes[a], (len(steps), 1)), 0.3)
        inside_world = np.abs(c).max(axis=(1, 2)) < w.raster.half - 1
        if not inside_world.any():
            continue
        on_road = w.raster.drivable_at(c[inside_world]).all(axis=1)
        if on_road.mean() <= 0.995:
            out.append(f"seed {w.seed} agent {a}: off the road at {np.mean(~on_road):.1%} of its steps")
    return out


def kinematic_problems(w: World) -> list[str]:
    """Track gaps, |acceleration| >= 9 m/s^2, yaw rate >= 1.2 rad/s, heading off the motion."""
    tr = w.tracks
    out = []
    for a in _moving(w):
        steps = np.flatnonzero(tr.valid[a])
        if len(steps) < 5:
            continue
        if not (np.diff(steps) == 1).all():
            out.append(f"seed {w.seed} agent {a}: track has a gap")
            continue
        v = np.diff(tr.positions[a, steps], axis=0) / DT
        speed = np.linalg.norm(v, axis=1)
        acc = np.abs(np.diff(speed) / DT).max()
        if acc >= 9.0:
            out.append(f"seed {w.seed} agent {a}: |accel| {acc:.1f} m/s^2")
        yaw_rate = np.abs(np.diff(np.unwrap(tr.headings[a, steps])) / DT).max()
        if yaw_rate >= 1.2:
            out.append(f"seed {w.seed} agent {a}: yaw rate {yaw_rate:.2f} rad/s")
        fast = speed > 1.0
        mot = np.arctan2(v[fast, 1], v[fast, 0])
        err = np.abs((mot - tr.headings[a, steps][1:][fast] + np.pi) % (2 * np.pi) - np.pi)
        if (err >= 0.2).any():
            out.append(f"seed {w.seed} agent {a}: heading {err.max():.2f} rad off the motion")
    return out


def ego_problems(w: World) -> list[str]:
    """The ego must be a vehicle, valid throughout, starting in the ego square, and really drive."""
    tr = w.tracks
    e = tr.ego
    out = []
    if tr.types[e] != AgentType.VEHICLE or tr.parked[e]:
        out.append(f"seed {w.seed}: the ego is not a moving vehicle")
    if not tr.valid[e].all():
        out.append(f"seed {w.seed}: the ego is not valid at every step")
    if np.abs(tr.positions[e, 0]).max() > w.config.ego_half_m + w.config.lane_width_m:
        out.append(f"seed {w.seed}: the ego starts at {tr.positions[e, 0]}, outside the map centre")
    if np.linalg.norm(tr.positions[e, -1] - tr.positions[e, 0]) <= 10:
        out.append(f"seed {w.seed}: the ego hardly moves")
    return out


def edge_problems(w: World) -> list[str]:
    """Moving vehicles may appear (after step 0) and vanish (before the end) only beyond the
    rendered world, never in the middle of the map."""
    tr = w.tracks
    T = tr.valid.shape[1]
    out = []
    for a in _moving(w):
        steps = np.flatnonzero(tr.valid[a])
        ends = ([steps[0]] if steps[0] > 0 else []) + ([steps[-1]] if steps[-1] < T - 1 else [])
        for t in ends:
            if np.abs(tr.positions[a, t]).max() < w.config.world_half_m:
                where = tr.positions[a, t].round(1)
                out.append(f"seed {w.seed} agent {a}: appears or vanishes at step {t} at {where}")
    return out


def stop_line_crossings(w: World) -> list[tuple[int, int, int, int]]:
    """(junction, phase, agent, step) for every moving vehicle whose centre crosses the stop line of
    an arm lane into a signalised junction (from behind the line to on or past it, within half a
    lane of the lane's end point), found from the tracks and the lane geometry alone."""
    tr, net, sig = w.tracks, w.network, w.tracks.signals
    out = []
    for ln in net.lanes:
        if ln.kind != "arm" or ln.junction not in sig.lights or not ln.successors:
            continue
        phase = sig.phase[ln.successors[0]]
        p, h = ln.xy[-1], float(ln.heading[-1])
        u, n = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
        for a in _moving(w):
            rel = tr.positions[a] - p
            along, across = rel @ u, rel @ n
            ok = tr.valid[a, 1:] & tr.valid[a, :-1] & (np.abs(across[1:]) < net.lane_width / 2)
            hit = ok & (along[:-1] < 0) & (along[1:] >= 0)
            out += [(ln.junction, phase, int(a), int(t) + 1) for t in np.flatnonzero(hit)]
    return out


def signal_problems(w: World) -> list[str]:
    """Vehicles that cross a signalised stop line while the crossing phase has green."""
    sig = w.tracks.signals
    out = []
    for j, phase, a, t in stop_line_crossings(w):
        if sig.lights[j].state(1 - phase, t * DT) == "green":
            out.append(f"seed {w.seed} agent {a}: crosses junction {j}'s line at step {t} against the light")
    return out


def label_problems(w: World) -> list[str]:
    """Annotations must be a subset of the true tracks, the ego annotated throughout, labels at
    10 Hz equal to the true poses plus the annotation error where annotated (none on the ego), and
    the headings the true ones."""
    tr, lab = w.tracks, w.labels
    out = []
    if (lab.valid & ~tr.valid).any():
        out.append(f"seed {w.seed}: an agent is annotated where it does not exist")
    if not lab.valid[tr.ego].all():
        out.append(f"seed {w.seed}: the ego is not annotated at every step")
    noisy = tr.positions + lab.jitter
    if not w.config.keyframe_labels and not np.array_equal(lab.positions[lab.valid], noisy[lab.valid]):
        out.append(f"seed {w.seed}: 10 Hz labels differ from the true poses plus the annotation error")
    if lab.jitter[tr.ego].any():
        out.append(f"seed {w.seed}: the ego's labels carry an annotation error")
    if not w.config.keyframe_labels and not np.array_equal(lab.headings[lab.valid], tr.headings[lab.valid]):
        out.append(f"seed {w.seed}: 10 Hz label headings differ from the true ones")
    return out


ALL_CHECKS = (
    overlap_problems,
    off_road_problems,
    kinematic_problems,
    ego_problems,
    edge_problems,
    signal_problems,
    label_problems,
)


def all_problems(w: World) -> list[str]:
    """Every invariant violation of a world."""
    return [p for check in ALL_CHECKS for p in check(w)]
