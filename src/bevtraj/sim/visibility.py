"""Which agents the annotators label: visibility from the ego's LiDAR, hysteresis, 2 Hz keyframes.

nuScenes labels exist only for boxes its LiDAR (or radar) hit, so an agent enters the annotated set
when it comes into view and leaves it when it drives out of range or behind a building. The world
does the same on its true tracks, after traffic is simulated (it works for whatever agents exist):

1. **Per-step visibility** (:func:`lidar_returns`, every 10 Hz step): an agent is visible when some
   ray of the ego's LiDAR would hit its box. A polar depth buffer around the LiDAR, azimuth bins of
   ``VIS_AZIMUTH_BIN_DEG``, holds every (box, bin) pair of the occluders (static scenery plus every
   agent that exists at that step, the ego excluded) with the ray's horizontal entry distance into
   the box. Heights are taken coarsely: every occluder stands on the ground (boxes raised above
   ``VIS_MAX_OCCLUDER_BOTTOM_M``, tree canopies, occlude nothing), so in one bin an occluder hides
   the rays below the highest elevation that meets it (its top front edge, or the far edge of its
   roof when that is below the sensor). In each bin, the LiDAR's beams (``lidar_beams`` slopes
   over ``lidar_elevation_deg``) whose elevation crosses the part of the agent's box above
   everything nearer are its returns there; an agent within the LiDAR's range is visible with at
   least ``VIS_MIN_RETURNS`` returns over its bins.
2. **Hysteresis** (:func:`fill_gaps`): annotators keep a track through brief occlusions, so a run
   of at most ``VIS_GAP_STEPS`` invisible steps between two visible ones stays annotated.
3. **Labelled at all** (:func:`labelled_tracks`, ``sim-6``): a vehicle is annotated only when at
   some step its box had at least ``VIS_MIN_VEHICLE_TRACK_RETURNS`` returns, enough to be sure of
   a car's location and shape (nuScenes' rule); a far or mostly hidden parked car that only ever
   shows a few returns is not labelled, as in nuScenes. Without it 75 % of the world's vehicle
   tracks never moved against nuScenes-mini's 65.5 % (21 % never came within 50 m of the ego,
   against 7 %); with it 67.7 % (see ``parameters``).
4. **2 Hz labelling** (optional, :func:`keyframe_labels`): ground truth kept only at every 5th step
   (the keyframes, aligned to the sensor frames) and linearly interpolated in between, valid only
   from the first to the last annotated keyframe of each run of consecutive annotated keyframes
   (as ScenarioNet's nuScenes conversion does).
5. **Label jitter** (:func:`label_jitter`, ``config.label_jitter_m``; 0 = off): nuScenes' boxes are
   drawn by hand at each 2 Hz keyframe, and their centres carry an error that differentiating the
   tracks amplifies (nuScenes-mini's |jerk| p50 is 2.2 m/s³ against the world's 0.4 without it). At
   every keyframe each agent's labelled centre is moved by a random offset: along its heading a
   Gaussian mixture (core std ``label_jitter_m`` for a 4.5 m car, a share
   ``LABEL_JITTER_OUTLIER_SHARE`` of the boxes ``LABEL_JITTER_OUTLIER_SCALE`` times wider: nuScenes'
   tails are heavy), across it ``LABEL_JITTER_LATERAL`` times that, scaled by the square root of
   the box's size and by its true speed up to ``LABEL_JITTER_FULL_SPEED`` (standing and static
   agents keep their box, as nuScenes' annotators do); the offsets are linearly interpolated onto
   the steps between keyframes (as ScenarioNet interpolates nuScenes' keyframes). Headings are left
   alone (nuScenes keeps a box's yaw constant on straight driving), the ego is never moved (its pose
   is odometry), and velocities stay backward differences of the labelled positions. Seeded from the
   scene seed; with ``keyframe_labels`` the interpolated keyframes are the jittered ones.

The ego is always annotated. Shapes: A agents, T steps, B boxes, P (box, bin) pairs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevtraj.conventions import DT, KEYFRAME_STRIDE, AgentType
from bevtraj.geometry import wrap_angle
from bevtraj.sim.config import SensorConfig, WorldConfig
from bevtraj.sim.lidar import LIDAR_MOUNT, beam_slopes
from bevtraj.sim.parameters import (
    LABEL_JITTER_FULL_SPEED,
    LABEL_JITTER_LATERAL,
    LABEL_JITTER_OUTLIER_SCALE,
    LABEL_JITTER_OUTLIER_SHARE,
    LABEL_JITTER_REF_SIZE_M,
    VIS_AZIMUTH_BIN_DEG,
    VIS_GAP_STEPS,
    VIS_MAX_OCCLUDER_BOTTOM_M,
    VIS_MIN_RETURNS,
    VIS_MIN_VEHICLE_TRACK_RETURNS,
)
from bevtraj.sim.raycast import columns_for, footprint_slab
from bevtraj.sim.scenery import Boxes
from bevtraj.sim.traffic import Tracks
from bevtraj.typing import NDArrayB, NDArrayF, NDArrayI

_SLOPE_CLIP = 50.0
"""Slopes (dz per metre) are clipped to +-this, so the segmented running maximum can offset bins."""


@dataclass(frozen=True)
class Labels:
    """The annotated tracks of a world (what its ``Scene`` carries).

    Attributes:
        valid: (A, T) bool, annotated steps (a subset of the steps where the agent exists).
        positions: (A, T, 2) labelled world x, y (the true ones, or 2 Hz interpolated ones).
        headings: (A, T) labelled yaw.
        keyframe: (T,) bool, steps that are real annotations (all of them at 10 Hz).
        jitter: (A, T, 2) the annotation error added to the true positions (:func:`label_jitter`;
            zeros when off): at 10 Hz ``positions == true positions + jitter`` where annotated.
    """

    valid: NDArrayB
    positions: NDArrayF
    headings: NDArrayF
    keyframe: NDArrayB
    jitter: NDArrayF


def _entry_exit(
    origin: NDArrayF, boxes: Boxes, box: NDArrayI, az: NDArrayF, col: NDArrayI
) -> tuple[NDArrayF, NDArrayF]:
    """(P,) horizontal distances at which the ray of azimuth ``az[col]`` enters and leaves box
    ``box`` (entry inf: it misses). Trigonometry per box and per bin, then gathered per pair."""
    rel = origin - boxes.center[box]
    c, s = np.cos(boxes.yaw)[box], np.sin(boxes.yaw)[box]
    lx, ly = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
    hx, hy = boxes.half[box, 0], boxes.half[box, 1]
    t_in, t_out, _, _ = footprint_slab(lx, ly, c, s, np.cos(az)[col], np.sin(az)[col], hx, hy)
    return np.where((t_out > t_in) & (t_in > 0), t_in, np.inf), t_out


def box_returns(origin: NDArrayF, boxes: Boxes, targets: NDArrayB, cfg: SensorConfig) -> NDArrayF:
    """How many returns (beam x azimuth bin) a LiDAR at ``origin`` would put on each of ``targets``
    among ``boxes`` (see the module docstring).

    Args:
        origin: (2,) world x, y of the LiDAR (at height ``cfg.lidar_height_m``).
        boxes: The B boxes of the instant (occluders; the sensor's own box excluded).
        targets: (B,) bool, the boxes to judge (the others only occlude).
        cfg: The LiDAR's height, beam elevations and range.

    Returns:
        (B,) returns within range (0 for the other boxes).
    """
    out = np.zeros(len(boxes), dtype=np.float64)
    occl = boxes.z[:, 0] <= VIS_MAX_OCCLUDER_BOTTOM_M
    rel = boxes.center - origin
    reach = np.linalg.norm(rel, axis=1) - np.linalg.norm(boxes.half, axis=1)
    near = (reach < cfg.lidar_max_range_m) & (occl | targets)
    keep = np.flatnonzero(near)
    if not targets[keep].any():
        return out
    sub = boxes.select(near)
    corners = sub.corners() - origin
    base = np.arctan2(rel[keep, 1], rel[keep, 0])
    ang = wrap_angle(np.arctan2(corners[..., 1], corners[..., 0]) - base[:, None])
    bins = round(360.0 / VIS_AZIMUTH_BIN_DEG)
    centres = (np.arange(bins) + 0.5) * (2 * np.pi / bins) - np.pi
    pb, pc = columns_for(base + ang.min(axis=1), base + ang.max(axis=1), centres, full_circle=True)
    t_in, t_out = _entry_exit(origin, sub, pb, centres, pc)
    hit = np.isfinite(t_in)
    pb, pc, t_in, t_out = pb[hit], pc[hit], t_in[hit], t_out[hit]
    if not len(pb):
        return out
    height = cfg.lidar_height_m
    # The highest slope that meets the box: its top front edge, or the far edge of a roof below the sensor.
    rise = sub.z[pb, 1] - height
    top = np.clip(rise / np.where(rise >= 0, t_in, t_out), -_SLOPE_CLIP, _SLOPE_CLIP)
    bottom = (sub.z[pb, 0] - height) / t_in
    # The highest occluder top nearer than each pair in its bin: segmented exclusive running max.
    order = np.lexsort((t_in, pc))
    pb, pc, t_in, top, bottom = pb[order], pc[order], t_in[order], top[order], bottom[order]
    blocker = np.where(occl[keep][pb], top, -_SLOPE_CLIP) + 4 * _SLOPE_CLIP * pc
    running = np.maximum.accumulate(blocker)
    prev = np.empty_like(running)
    prev[0] = -np.inf
    prev[1:] = running[:-1]
    first = np.ones(len(pc), dtype=bool)
    first[1:] = pc[1:] != pc[:-1]
    prev = np.where(first, -np.inf, prev - 4 * _SLOPE_CLIP * pc)
    # Returns: the beams whose slope crosses the part of the box above everything nearer.
    slopes = beam_slopes(cfg)
    low = np.maximum(np.maximum(prev, bottom), -_SLOPE_CLIP)
    beams = np.searchsorted(slopes, top, side="right") - np.searchsorted(slopes, low, side="right")
    beams = np.where((t_in <= cfg.lidar_max_range_m) & targets[keep][pb], np.maximum(beams, 0), 0)
    out[keep] = np.bincount(pb, weights=beams, minlength=len(keep))
    return out


def lidar_returns(tracks: Tracks, static: Boxes, cfg: SensorConfig) -> NDArrayF:
    """(A, T) returns the ego's LiDAR would put on each agent's box at each step (0 where the agent
    does not exist; ego: 0).

    Args:
        tracks: The true tracks.
        static: The scenery's boxes (buildings, walls, vegetation, cones, barriers).
        cfg: The sensor rig (LiDAR height, elevations, range).
    """
    a, t_steps = tracks.valid.shape
    out = np.zeros((a, t_steps), dtype=np.float64)
    e = tracks.ego
    for t in range(t_steps):
        agents = tracks.boxes_at(t)
        if not len(agents):
            continue
        x, y = tracks.positions[e, t]
        c, s = np.cos(tracks.headings[e, t]), np.sin(tracks.headings[e, t])
        origin = np.array(
            [x + c * LIDAR_MOUNT[0] - s * LIDAR_MOUNT[1], y + s * LIDAR_MOUNT[0] + c * LIDAR_MOUNT[1]]
        )
        both = Boxes.concat([static, agents])
        targets = np.zeros(len(both), dtype=bool)
        targets[len(static) :] = True
        out[agents.instance, t] = box_returns(origin, both, targets, cfg)[len(static) :]
    return out


def labelled_tracks(returns: NDArrayF, types: NDArrayI) -> NDArrayB:
    """(A,) bool: the agents the annotators label at all (see the module docstring).

    Args:
        returns: (A, T) LiDAR returns per agent and step (:func:`lidar_returns`).
        types: (A,) ``AgentType`` of every agent.

    Returns:
        False for vehicles whose box never had ``VIS_MIN_VEHICLE_TRACK_RETURNS`` returns; True else.
    """
    if not returns.shape[1]:
        return np.ones(len(types), dtype=bool)
    return (types != AgentType.VEHICLE) | (returns.max(axis=1) >= VIS_MIN_VEHICLE_TRACK_RETURNS)


def fill_gaps(visible: NDArrayB, exists: NDArrayB, max_gap: int) -> NDArrayB:
    """Hysteresis: invisible runs of at most ``max_gap`` steps between two visible steps become visible.

    Args:
        visible: (A, T) bool per-step visibility.
        exists: (A, T) bool, where the agent exists (a filled step must exist).
        max_gap: Longest run of invisible steps that is filled.

    Returns:
        (A, T) bool.
    """
    out = visible.copy()
    t_steps = visible.shape[1]
    idx = np.arange(t_steps)[None]
    last_seen = np.maximum.accumulate(np.where(visible, idx, -1), axis=1)
    next_seen = np.minimum.accumulate(np.where(visible, idx, t_steps)[:, ::-1], axis=1)[:, ::-1]
    gap = next_seen - last_seen - 1
    fill = (last_seen >= 0) & (next_seen < t_steps) & (gap <= max_gap) & ~visible
    out |= fill
    return out & exists


def keyframe_steps(config: WorldConfig) -> NDArrayB:
    """(T,) bool: the 2 Hz keyframes (every 5th step, aligned to the sensor frames)."""
    steps = np.arange(config.num_steps)
    return np.asarray((steps - config.sensor_start) % KEYFRAME_STRIDE == 0)


def keyframe_labels(
    positions: NDArrayF, headings: NDArrayF, annotated: NDArrayB, keyframe: NDArrayB, ego: int
) -> tuple[NDArrayB, NDArrayF, NDArrayF]:
    """2 Hz labels: keyframe annotations linearly interpolated to every step (see module docstring).

    Args:
        positions: (A, T, 2) true positions.
        headings: (A, T) true headings.
        annotated: (A, T) bool, 10 Hz annotated steps (only keyframes are used).
        keyframe: (T,) bool keyframes.
        ego: The ego row (interpolated too, true outside the first .. last keyframe, always valid).

    Returns:
        (A, T) validity, (A, T, 2) positions and (A, T) headings.
    """
    keys = np.flatnonzero(keyframe)
    a, t_steps = annotated.shape
    valid = np.zeros((a, t_steps), dtype=bool)
    pos = positions.copy()
    head = headings.copy()
    on = annotated[:, keys]
    on[ego] = True
    for k in range(len(keys)):
        valid[on[:, k], keys[k]] = True
        if k + 1 == len(keys):
            break
        k0, k1 = keys[k], keys[k + 1]
        rows = np.flatnonzero(on[:, k] & on[:, k + 1])
        w = ((np.arange(k0 + 1, k1) - k0) / (k1 - k0))[None]
        p0, p1 = positions[rows, k0], positions[rows, k1]
        pos[rows, k0 + 1 : k1] = p0[:, None] + w[..., None] * (p1 - p0)[:, None]
        h0 = headings[rows, k0][:, None]
        head[rows, k0 + 1 : k1] = wrap_angle(
            h0 + w * wrap_angle(headings[rows, k1] - headings[rows, k0])[:, None]
        )
        valid[rows, k0 + 1 : k1] = True
    valid[ego] = True
    return valid, pos, head


def label_jitter(tracks: Tracks, keyframe: NDArrayB, sigma_m: float, rng: np.random.Generator) -> NDArrayF:
    """(A, T, 2) world-frame box-centre errors of the annotators (see the module docstring, 5.).

    One offset per agent and 2 Hz keyframe (``keyframe``, extended by one virtual keyframe before
    the first and after the last so that every step lies between two), linearly interpolated onto
    the steps between them: exact at the keyframes.

    Args:
        tracks: The true tracks (speed, heading and size of every agent at each keyframe).
        keyframe: (T,) bool keyframes, evenly spaced.
        sigma_m: Core along-heading std for a ``LABEL_JITTER_REF_SIZE_M`` box at full speed (m);
            0 gives zeros.
        rng: The random stream (every draw is made whatever ``sigma_m`` > 0 is).

    Returns:
        Offsets, zero on the ego's row.
    """
    a, t_steps = tracks.valid.shape
    keys = np.flatnonzero(keyframe)
    if sigma_m == 0 or not len(keys) or not a:
        return np.zeros((a, t_steps, 2), dtype=np.float64)
    stride = int(keys[1] - keys[0]) if len(keys) > 1 else KEYFRAME_STRIDE
    if keys[0] > 0:
        keys = np.concatenate(([keys[0] - stride], keys))
    if keys[-1] < t_steps - 1:
        keys = np.concatenate((keys, [keys[-1] + stride]))
    n = len(keys)
    z = rng.standard_normal((a, n, 2))
    wide = rng.random((a, n)) < LABEL_JITTER_OUTLIER_SHARE
    z *= np.where(wide, LABEL_JITTER_OUTLIER_SCALE, 1.0)[..., None]
    # True speed (backward difference at 10 Hz), heading and size at each (real or virtual) keyframe.
    at = np.clip(keys, 1, t_steps - 1)
    step = np.linalg.norm(tracks.positions[:, at] - tracks.positions[:, at - 1], axis=-1)
    moving = tracks.valid[:, at] & tracks.valid[:, at - 1]
    speed = np.where(moving, step / DT, 0.0)
    gain = np.clip(speed / LABEL_JITTER_FULL_SPEED, 0.0, 1.0) * sigma_m
    size = np.sqrt(tracks.sizes[:, :2] / np.asarray(LABEL_JITTER_REF_SIZE_M))
    lon = z[..., 0] * gain * size[:, :1]
    lat = z[..., 1] * gain * size[:, 1:2] * LABEL_JITTER_LATERAL
    h = tracks.headings[:, at]
    c, s = np.cos(h), np.sin(h)
    offsets = np.stack((c * lon - s * lat, s * lon + c * lat), axis=-1)
    offsets[tracks.ego] = 0.0
    # Linear interpolation between neighbouring keyframes (weight 0 at a keyframe: exact there).
    steps = np.arange(t_steps)
    seg = np.clip(np.searchsorted(keys, steps, side="right") - 1, 0, n - 2)
    w = ((steps - keys[seg]) / (keys[seg + 1] - keys[seg]))[None, :, None]
    out: NDArrayF = offsets[:, seg] * (1.0 - w) + offsets[:, seg + 1] * w
    return out


def annotate(tracks: Tracks, static: Boxes, config: WorldConfig, rng: np.random.Generator) -> Labels:
    """The labels of a world from its true tracks (see the module docstring).

    With ``config.visibility_labels`` off every existing step is annotated; with
    ``config.keyframe_labels`` on the labels are 2 Hz keyframes interpolated to 10 Hz; with
    ``config.label_jitter_m`` > 0 the labelled positions carry the annotators' error
    (:func:`label_jitter`).

    Args:
        tracks: The true tracks.
        static: The scenery's boxes.
        config: The world config.
        rng: The stream of the label jitter (unused when ``config.label_jitter_m`` is 0).

    Returns:
        The labels.
    """
    exists = tracks.valid
    if config.visibility_labels:
        returns = lidar_returns(tracks, static, config.sensors)
        annotated = fill_gaps(returns >= VIS_MIN_RETURNS, exists, VIS_GAP_STEPS)
        annotated &= labelled_tracks(returns, tracks.types)[:, None]
    else:
        annotated = exists.copy()
    annotated[tracks.ego] = exists[tracks.ego]
    keyframe = keyframe_steps(config)
    jitter = label_jitter(tracks, keyframe, config.label_jitter_m, rng)  # zeros when off
    positions: NDArrayF = np.add(tracks.positions, jitter, dtype=np.float64)
    if not config.keyframe_labels:
        return Labels(annotated, positions, tracks.headings, np.ones(config.num_steps, dtype=bool), jitter)
    valid, pos, head = keyframe_labels(positions, tracks.headings, annotated, keyframe, tracks.ego)
    return Labels(valid & exists, pos, head, keyframe, jitter)
