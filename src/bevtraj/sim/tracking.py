"""A tracking-error model: the agent tracks a detector + multi-object tracker would report.

The paper's end-to-end occupancy row (Table III, "E2E") feeds the predictor agent histories
"inferred from detection and tracking results" instead of the ground truth. The embedded world has no
detector, so :func:`perceive` degrades a scene's ground-truth tracks the way a tracker does, with
every effect a stated, seeded parameter (:class:`TrackingErrorModel`; all zero = perfect tracking):

1. **Field of view**: an agent is detectable only while it is inside the square of half side
   ``range_m`` around the ego (the BEV the sensors cover).
2. **Late track starts**: a track is confirmed a uniformly drawn 0 .. ``max_start_delay_steps``
   steps after its agent first becomes detectable; nothing is reported before.
3. **Missed frames**: each detection is lost independently with probability ``miss_prob``.
4. **Identity switches**: at every step, each pair of detected agents closer than
   ``id_switch_radius_m`` swaps its two track identities with probability ``id_switch_prob``; a track
   then continues on the other agent (its history is the one agent's before the switch and the
   other's after), keeping its own box size and class as a tracker does.
5. **Position / heading noise**: Gaussian, ``position_sigma_m`` per axis and ``heading_sigma_rad``
   (stationary std), correlated in time as a tracker's filtered state is: an AR(1) process with
   lag-one correlation ``noise_correlation`` per track (0 = independent per step; then 10 Hz
   differencing turns 0.2 m into about 3 m/s of velocity noise, far beyond a real tracker's).
6. **False tracks**: ``false_tracks_per_step`` new spurious tracks per step on average (Poisson),
   each lasting a geometric number of steps with mean ``false_track_mean_steps``, placed uniformly in
   the field of view, heading uniform, moving straight at a uniform 0 .. ``false_track_max_speed``
   m/s, reported as 4.5 x 1.9 m vehicles.

The ego track is never changed (ego motion is known from odometry). Perceived tracks get new ids
(``trk:<id>`` for the track that starts on agent ``<id>``, ``false:<n>`` for false tracks), so
nothing downstream can pair them with the ground truth by id. Everything else of the scene
(timestamps, sensors, labels, tags) is kept. Deterministic per (``seed``, scene name).
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, fields, replace

import numpy as np

from bevtraj.conventions import BEV_RANGE_M, DT, AgentType
from bevtraj.data.schema import Scene
from bevtraj.typing import NDArray

FALSE_TRACK_SIZE = (4.5, 1.9, 1.7)
"""Length, width, height (m) of a false track's box."""


@dataclass(frozen=True)
class TrackingErrorModel:
    """Parameters of :func:`perceive` (see the module docstring for what each does).

    Attributes:
        position_sigma_m: Stationary std of the position noise per axis (m).
        heading_sigma_rad: Stationary std of the heading noise (rad).
        noise_correlation: Lag-one (0.1 s) correlation of the AR(1) noise, in [0, 1).
        miss_prob: Probability that a detection is missed at a step.
        max_start_delay_steps: Largest confirmation delay of a new track (10 Hz steps).
        id_switch_prob: Per step and close pair, probability that the two swap identities.
        id_switch_radius_m: Pairs closer than this may swap (centre distance, m).
        false_tracks_per_step: Mean number of false tracks born per step.
        false_track_mean_steps: Mean length of a false track (steps, >= 1).
        false_track_max_speed: Largest speed of a false track (m/s).
        range_m: Half side of the field of view around the ego (m).
        seed: Seed (combined with the scene name).
    """

    position_sigma_m: float = 0.2
    heading_sigma_rad: float = 0.03
    noise_correlation: float = 0.95
    miss_prob: float = 0.1
    max_start_delay_steps: int = 5
    id_switch_prob: float = 0.05
    id_switch_radius_m: float = 3.0
    false_tracks_per_step: float = 0.05
    false_track_mean_steps: float = 10.0
    false_track_max_speed: float = 3.0
    range_m: float = BEV_RANGE_M
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"TrackingErrorModel.{f.name}: must be a finite number, got {value!r}")
        for name in ("miss_prob", "id_switch_prob", "noise_correlation"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(
                    f"TrackingErrorModel.{name}: must lie in [0, 1), got {getattr(self, name)!r}"
                )
        nonneg = ("position_sigma_m", "heading_sigma_rad", "id_switch_radius_m", "false_tracks_per_step")
        for name in (*nonneg, "false_track_max_speed"):
            if getattr(self, name) < 0:
                raise ValueError(f"TrackingErrorModel.{name}: must be >= 0, got {getattr(self, name)!r}")
        if not isinstance(self.max_start_delay_steps, int) or self.max_start_delay_steps < 0:
            raise ValueError(
                f"TrackingErrorModel.max_start_delay_steps: must be an integer >= 0, "
                f"got {self.max_start_delay_steps!r}"
            )
        if self.false_track_mean_steps < 1:
            raise ValueError(
                "TrackingErrorModel.false_track_mean_steps: must be >= 1, "
                f"got {self.false_track_mean_steps!r}"
            )
        if self.range_m <= 0:
            raise ValueError(f"TrackingErrorModel.range_m: must be > 0, got {self.range_m!r}")

    @staticmethod
    def perfect(range_m: float = BEV_RANGE_M) -> TrackingErrorModel:
        """No error at all: every agent in the field of view is reported exactly from its first step."""
        return TrackingErrorModel(0.0, 0.0, 0.0, 0.0, 0, 0.0, 0.0, 0.0, 1.0, 0.0, range_m)

    def with_updates(self, **changes: float) -> TrackingErrorModel:
        return replace(self, **changes)  # type: ignore[arg-type]

    def describe(self) -> str:
        """One line naming every parameter, for reports."""
        return ", ".join(f"{f.name}={getattr(self, f.name)}" for f in fields(self))


def in_view(scene: Scene, range_m: float) -> NDArray:
    """(A, T) bool: agent valid and inside the square of half side ``range_m`` around the valid ego."""
    pos = np.asarray(scene.positions, dtype=np.float64)
    valid = np.asarray(scene.valid, dtype=bool)
    e = scene.ego_index
    rel = pos - pos[e][None]
    c, s = np.cos(scene.headings[e])[None], np.sin(scene.headings[e])[None]
    ex, ey = c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]
    return valid & valid[e][None] & (np.abs(ex) < range_m) & (np.abs(ey) < range_m)


def perceive(scene: Scene, model: TrackingErrorModel) -> Scene:
    """The scene as the tracker of ``model`` would report it (see the module docstring).

    Args:
        scene: The ground-truth scene (A agents, T steps).
        model: The error parameters.

    Returns:
        A scene with the ego unchanged and the perceived tracks (some dropped, some false) as agents.
    """
    rng = np.random.default_rng([model.seed, zlib.crc32(scene.name.encode())])
    a, t = scene.num_agents, scene.num_steps
    ego = scene.ego_index
    others = np.arange(a) != ego
    detectable = in_view(scene, model.range_m) & others[:, None]
    first = np.where(detectable.any(axis=1), np.argmax(detectable, axis=1), t)
    delay = rng.integers(0, model.max_start_delay_steps + 1, size=a)
    confirmed = np.arange(t)[None] >= (first + delay)[:, None]
    missed = rng.random((a, t)) < model.miss_prob
    detected = detectable & confirmed & ~missed

    owner = _identity_switches(scene, detected, model, rng)  # (A, T): agent tracked by row r at t
    steps = np.arange(t)[None]
    valid = detected[owner, steps]
    pos = np.asarray(scene.positions, dtype=np.float64)[owner, steps]
    heads = np.asarray(scene.headings, dtype=np.float64)[owner, steps]
    pos = pos + ar1_noise(rng, pos.shape, model.position_sigma_m, model.noise_correlation)
    heads = heads + ar1_noise(rng, heads.shape, model.heading_sigma_rad, model.noise_correlation)
    pos[ego], heads[ego], valid[ego] = scene.positions[ego], scene.headings[ego], scene.valid[ego]
    pos, heads = np.where(valid[..., None], pos, 0.0), np.where(valid, heads, 0.0)

    ids = [aid if r == ego else f"trk:{aid}" for r, aid in enumerate(scene.agent_ids)]
    types = np.asarray(scene.agent_types, dtype=np.int64)
    sizes = np.asarray(scene.sizes, dtype=np.float64)
    fp_pos, fp_heads, fp_valid = _false_tracks(scene, model, rng)
    keep = valid.any(axis=1) | (np.arange(a) == ego)
    rows = np.flatnonzero(keep)
    n_fp = len(fp_valid)
    return replace(
        scene,
        agent_ids=tuple(ids[r] for r in rows) + tuple(f"false:{i}" for i in range(n_fp)),
        agent_types=np.concatenate((types[rows], np.full(n_fp, int(AgentType.VEHICLE), np.int64))),
        sizes=np.concatenate((sizes[rows], np.tile(FALSE_TRACK_SIZE, (n_fp, 1)))),
        positions=np.concatenate((pos[rows], fp_pos)),
        headings=np.concatenate((heads[rows], fp_heads)),
        valid=np.concatenate((valid[rows], fp_valid)),
        ego_index=int(np.flatnonzero(rows == ego)[0]),
    )


def ar1_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma: float, rho: float) -> NDArray:
    """Zero-mean AR(1) noise along axis 1 (time): stationary std ``sigma``, lag-one correlation ``rho``.

    Args:
        rng: The random stream.
        shape: (A, T, ...) output shape.
        sigma: Stationary standard deviation.
        rho: Lag-one correlation in [0, 1).

    Returns:
        ``e[:, 0] = sigma * z_0``, ``e[:, t] = rho * e[:, t-1] + sqrt(1 - rho^2) * sigma * z_t``.
    """
    z = rng.normal(0.0, 1.0, shape) * sigma
    out = np.empty(shape)
    out[:, 0] = z[:, 0]
    innovation = math.sqrt(1.0 - rho**2)
    for t in range(1, shape[1]):
        out[:, t] = rho * out[:, t - 1] + innovation * z[:, t]
    return out


def _identity_switches(
    scene: Scene, detected: NDArray, model: TrackingErrorModel, rng: np.random.Generator
) -> NDArray:
    """(A, T) int: the agent each track row follows at every step (identity until a swap)."""
    a, t = detected.shape
    owner = np.empty((a, t), dtype=np.int64)
    current = np.arange(a)  # current[r] = agent of track r
    row_of = np.arange(a)  # row_of[agent] = track following it
    pos = np.asarray(scene.positions, dtype=np.float64)
    for step in range(t):
        if model.id_switch_prob > 0:
            seen = np.flatnonzero(detected[:, step])
            if len(seen) > 1:
                d = np.linalg.norm(pos[seen, step][:, None] - pos[seen, step][None], axis=-1)
                i, j = np.nonzero(np.triu(d < model.id_switch_radius_m, k=1))
                for p in rng.permutation(len(i)):
                    if rng.random() < model.id_switch_prob:
                        ai, aj = seen[i[p]], seen[j[p]]
                        ri, rj = row_of[ai], row_of[aj]
                        current[ri], current[rj] = aj, ai
                        row_of[ai], row_of[aj] = rj, ri
        owner[:, step] = current
    return owner


def _false_tracks(
    scene: Scene, model: TrackingErrorModel, rng: np.random.Generator
) -> tuple[NDArray, NDArray, NDArray]:
    """Positions (F, T, 2), headings (F, T) and validity (F, T) of the false tracks."""
    t = scene.num_steps
    ego = scene.ego_index
    births = (
        rng.poisson(model.false_tracks_per_step, size=t) if model.false_tracks_per_step > 0 else np.zeros(t)
    )
    births = births * np.asarray(scene.valid[ego], dtype=np.int64)
    n = int(births.sum())
    pos, heads, valid = np.zeros((n, t, 2)), np.zeros((n, t)), np.zeros((n, t), dtype=bool)
    starts = np.repeat(np.arange(t), births.astype(np.int64))
    for k, start in enumerate(starts):
        length = int(rng.geometric(1.0 / model.false_track_mean_steps))
        local = rng.uniform(-model.range_m, model.range_m, size=2)
        yaw = rng.uniform(-np.pi, np.pi)
        speed = rng.uniform(0.0, model.false_track_max_speed)
        ex, ey, eh = (
            scene.positions[ego, start, 0],
            scene.positions[ego, start, 1],
            scene.headings[ego, start],
        )
        world = np.array([ex, ey]) + np.array(
            [
                math.cos(eh) * local[0] - math.sin(eh) * local[1],
                math.sin(eh) * local[0] + math.cos(eh) * local[1],
            ]
        )
        span = np.arange(int(start), min(int(start) + length, t))
        direction = np.array([math.cos(eh + yaw), math.sin(eh + yaw)])
        pos[k, span] = world + np.outer((span - start) * DT * speed, direction)
        heads[k, span] = eh + yaw
        valid[k, span] = True
    return pos, heads, valid
