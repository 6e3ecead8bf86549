"""Checks a simulated traffic against the invariants every scene must satisfy, so a rare bad draw
is redrawn (see ``world.build_world``) instead of being written silently.

The traffic model avoids all of these by construction in almost every scene; this is the net for
the rest (e.g. a lane change squeezed between two junctions).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from bevtraj.conventions import DT, AgentType
from bevtraj.geometry import box_corners
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.raster import WorldRaster
from bevtraj.sim.traffic import Tracks
from bevtraj.typing import NDArrayF

MAX_ACCEL = 8.9
"""|Longitudinal acceleration| (m/s^2) from finite differences of the positions."""
MAX_YAW_RATE = 1.15
"""|Yaw rate| (rad/s) from finite differences of the headings."""
MAX_HEADING_ERROR = 0.19
"""Heading vs direction of motion (rad) whenever faster than 1 m/s."""
MIN_ON_ROAD = 0.996
"""Fraction of its steps a moving vehicle's (0.3 m shrunk) corners all lie on drivable ground."""
OVERLAP_SHRINK_M = 0.04
"""Boxes are shrunk by this before the overlap test (touching is not overlapping)."""


def _separated(a: NDArrayF, b: NDArrayF) -> npt.NDArray[np.bool_]:
    """Separating-axis test of box pairs given as corners (P, 4, 2): True where they do not touch."""
    sep = np.zeros(len(a), dtype=bool)
    for box in (a, b):
        for k in (0, 1):
            edge = box[:, k + 1] - box[:, k]
            axis = np.stack((-edge[:, 1], edge[:, 0]), -1)[:, None]  # (P, 1, 2)
            pa, pb = (a * axis).sum(-1), (b * axis).sum(-1)  # (P, 4)
            sep |= (pa.max(1) < pb.min(1)) | (pb.max(1) < pa.min(1))
    return sep


PAIR_CHUNK = 4096
"""Box pairs tested at once over all steps (bounds the memory of the overlap test)."""


def _overlaps(tr: Tracks) -> list[str]:
    """Vehicles, cyclists and static objects (type OTHER) whose boxes intersect at some step.

    Static agents (``tr.parked``: valid all scene, never moving) are tested against each other
    once, at step 0; every pair with a moving agent at every step both are valid.
    """
    kinds = [AgentType.VEHICLE, AgentType.CYCLIST, AgentType.OTHER]
    rows = np.flatnonzero(np.isin(tr.types, kinds))
    if len(rows) < 2:
        return []
    half_l = tr.sizes[rows, 0] / 2 - OVERLAP_SHRINK_M
    half_w = tr.sizes[rows, 1] / 2 - OVERLAP_SHRINK_M
    radius = np.hypot(half_l, half_w)
    static = np.flatnonzero(tr.parked[rows])
    out: list[str] = []
    # Static pairs at step 0 (broad phase first: their number grows with the square of the count).
    if len(static) > 1:
        xy = tr.positions[rows[static], 0]
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        i, j = np.nonzero(np.triu(d < radius[static][:, None] + radius[static][None], 1))
        out += _pair_hits(tr, rows, half_l, half_w, static[i], static[j], np.zeros(len(i), np.intp))
    # Pairs with a moving agent, at every step.
    i, j = np.triu_indices(len(rows), 1)
    keep = ~tr.parked[rows[i]] | ~tr.parked[rows[j]]
    i, j = i[keep], j[keep]
    for k in range(0, len(i), PAIR_CHUNK):
        a, b = i[k : k + PAIR_CHUNK], j[k : k + PAIR_CHUNK]
        near = np.linalg.norm(tr.positions[rows[a]] - tr.positions[rows[b]], axis=-1)
        near = (near < (radius[a] + radius[b])[:, None]) & tr.valid[rows[a]] & tr.valid[rows[b]]
        pair, t = np.nonzero(near)
        out += _pair_hits(tr, rows, half_l, half_w, a[pair], b[pair], t)
        if len(out) >= 3:
            break
    return out[:3]


def _pair_hits(
    tr: Tracks,
    rows: npt.NDArray[np.intp],
    half_l: NDArrayF,
    half_w: NDArrayF,
    a: npt.NDArray[np.intp],
    b: npt.NDArray[np.intp],
    t: npt.NDArray[np.intp],
) -> list[str]:
    """Problems of the box pairs (``rows[a]``, ``rows[b]``) at steps ``t`` (each (P,)) that intersect."""
    if len(a) == 0:
        return []
    ra, rb = rows[a], rows[b]
    ca = box_corners(tr.positions[ra, t], tr.headings[ra, t], half_l[a], half_w[a])
    cb = box_corners(tr.positions[rb, t], tr.headings[rb, t], half_l[b], half_w[b])
    hit = ~_separated(ca, cb)
    return [f"agents {ra[k]} and {rb[k]} overlap at step {t[k]}" for k in np.flatnonzero(hit)[:3]]


def _kinematics(tr: Tracks, moving: npt.NDArray[np.intp]) -> list[str]:
    out = []
    for a in moving:
        steps = np.flatnonzero(tr.valid[a])
        if len(steps) < 5:
            continue
        if steps[-1] - steps[0] != len(steps) - 1:
            out.append(f"agent {a}: its track has a gap")
            continue
        v = np.diff(tr.positions[a, steps], axis=0) / DT
        speed = np.hypot(v[:, 0], v[:, 1])
        acc = float(np.abs(np.diff(speed)).max()) / DT
        yaw_rate = float(np.abs(np.diff(np.unwrap(tr.headings[a, steps]))).max()) / DT
        fast = speed > 1.0
        motion = np.arctan2(v[fast, 1], v[fast, 0])
        err = np.abs(np.angle(np.exp(1j * (motion - tr.headings[a, steps[1:]][fast]))))
        if acc > MAX_ACCEL:
            out.append(f"agent {a}: |acceleration| {acc:.1f} m/s^2")
        if yaw_rate > MAX_YAW_RATE:
            out.append(f"agent {a}: yaw rate {yaw_rate:.2f} rad/s")
        if err.size and err.max() > MAX_HEADING_ERROR:
            out.append(f"agent {a}: heading {err.max():.2f} rad off its motion")
    return out


def _on_road(tr: Tracks, moving: npt.NDArray[np.intp], raster: WorldRaster) -> list[str]:
    out = []
    for a in moving:
        steps = np.flatnonzero(tr.valid[a])
        c = box_corners(
            tr.positions[a, steps],
            tr.headings[a, steps],
            np.full(len(steps), tr.sizes[a, 0] / 2 - 0.3),
            np.full(len(steps), tr.sizes[a, 1] / 2 - 0.3),
        )
        inside = np.abs(c).max(axis=(1, 2)) < raster.half - 1
        if inside.any():
            on = raster.drivable_at(c[inside]).all(axis=1).mean()
            if on < MIN_ON_ROAD:
                out.append(f"agent {a}: off the drivable area at {1 - on:.1%} of its steps")
    return out


def _edges(tr: Tracks, moving: npt.NDArray[np.intp], cfg: WorldConfig) -> list[str]:
    """Moving vehicles appear (after step 0) and vanish (before the end) only beyond the world."""
    out = []
    last = tr.valid.shape[1] - 1
    for a in moving:
        steps = np.flatnonzero(tr.valid[a])
        for t in {int(steps[0]), int(steps[-1])} - {0, last}:
            if np.abs(tr.positions[a, t]).max() < cfg.world_half_m:
                out.append(f"agent {a}: appears or vanishes at step {t} inside the world")
    return out


def traffic_problems(tracks: Tracks, raster: WorldRaster, cfg: WorldConfig) -> list[str]:
    """Every invariant the traffic of a scene breaks (empty when it is valid).

    Args:
        tracks: The simulated traffic (positions (A, T, 2), headings (A, T), valid (A, T), ...).
        raster: The world rasters (drivable area).
        cfg: The world configuration.

    Returns:
        One line per problem found (at most a few per kind).
    """
    tr = tracks
    moving = np.flatnonzero(np.isin(tr.types, [AgentType.VEHICLE, AgentType.CYCLIST]) & ~tr.parked)
    out = _overlaps(tr) + _kinematics(tr, moving) + _on_road(tr, moving, raster) + _edges(tr, moving, cfg)
    e = tr.ego
    if not tr.valid[e].all() or np.linalg.norm(tr.positions[e, -1] - tr.positions[e, 0]) <= 10:
        out.append("the ego is not a vehicle driving through the whole scene")
    return out
