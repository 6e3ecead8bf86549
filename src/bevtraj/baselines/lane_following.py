"""Lane-following baseline: no learning, the HD map alone (``bevtraj evaluate --model lane_following``).

For each target (slot 0, target frame, so its heading at "now" is 0):

1. **Match.** Every lane-centreline piece of the sample's map crop (``Batch.map_*``) is a candidate
   when the target's last valid position lies within ``max_distance_m`` of it and the piece's
   direction at the closest point is within ``max_heading_rad`` of the target's heading; the
   matches are the candidates whose distance is within ``match_margin_m`` of the best one (so a
   target between two lanes matches both, a target in its lane only that lane).
2. **Follow.** From each match the lane graph (``map_successors``) is walked depth-first until the
   path covers the distance the target drives in 6 s at its current speed (the norm of its last
   backward-difference velocity); every branch is a route. A route that ends (no successor, the
   edge of the crop, or a successor already on the route: cycles are cut) continues straight
   along its last direction. The target moves along the route at constant speed; its lateral
   offset from the centreline fades linearly over the first ``merge_distance_m`` it drives.
3. **Score.** Each route's weight is its heading agreement
   ``exp(-(d0^2 + d1^2) / (2 heading_sigma_rad^2))``: ``d0`` is the angle between the route and
   the target's heading at the match, ``d1`` the angle between the route's direction
   ``lookahead_s`` ahead (at the current speed) and the target's heading extrapolated with its
   yaw rate (the CTRV estimate). Routes that run within ``dedupe_m`` of a better one at every step
   are merged into it (the better weight kept). The ``k`` best routes are the modes; their
   probabilities are the normalised weights.

With no lane in the crop, or no match, the target gets the constant-velocity trajectory. With fewer
routes than ``k``, the remaining modes repeat the best one with probability 0, so every batch has K
= ``k`` modes. ``stats`` counts the targets of each kind (matched, fallbacks). Sigmas are the fixed
:data:`~bevtraj.baselines.constant_velocity.DEFAULT_SIGMA_M`, rho 0.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
import torch

from bevtraj.baselines.constant_velocity import DEFAULT_SIGMA_M, ConstantVelocity, target_history
from bevtraj.baselines.ctrv import CTRV
from bevtraj.conventions import DT, FUTURE_STEPS
from bevtraj.data.map_crop import VectorMapConfig
from bevtraj.data.schema import Batch, DataError
from bevtraj.data.vector_map import CENTRELINE_TYPES
from bevtraj.geometry import wrap_angle
from bevtraj.prediction import Prediction
from bevtraj.typing import NDArray

MAX_ROUTES = 64
"""Most routes enumerated per target before scoring (a bound on junction-dense crops)."""


@dataclass(frozen=True)
class _Match:
    piece: int
    point: NDArray  # (2,) closest point on the centreline
    distance: float
    start: int  # index of the segment's first point in the piece


class LaneFollowing:
    """Follow the lane graph from the target's matched lane (see the module docstring).

    Args:
        k: Most modes (routes) per target.
        max_distance_m: Largest distance from the target to a matched centreline.
        max_heading_rad: Largest angle between the target's heading and a matched centreline.
        match_margin_m: Matches are the candidates within this much of the best distance.
        heading_sigma_rad: Width of the heading-agreement weight.
        lookahead_s: Look-ahead time of the second heading-agreement term.
        merge_distance_m: Driven distance over which the lateral offset fades out.
        dedupe_m: Routes closer than this at every step are one route.
        sigma: Fixed standard deviation written into sigma_x and sigma_y.
        vector_map: The map crop the data must carry (``evaluate`` builds the windows with it).
    """

    uses_sensors = False

    def __init__(
        self,
        k: int = 6,
        max_distance_m: float = 2.5,
        max_heading_rad: float = np.pi / 4,
        match_margin_m: float = 1.0,
        heading_sigma_rad: float = 0.3,
        lookahead_s: float = 1.0,
        merge_distance_m: float = 20.0,
        dedupe_m: float = 1.0,
        sigma: float = DEFAULT_SIGMA_M,
        vector_map: VectorMapConfig | None = None,
    ) -> None:
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        positive = {
            "max_distance_m": max_distance_m,
            "max_heading_rad": max_heading_rad,
            "heading_sigma_rad": heading_sigma_rad,
            "merge_distance_m": merge_distance_m,
            "dedupe_m": dedupe_m,
            "sigma": sigma,
        }
        for name, value in positive.items():
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value}")
        if not (match_margin_m >= 0 and lookahead_s >= 0):
            raise ValueError("match_margin_m and lookahead_s must be >= 0")
        self.k = int(k)
        self.max_distance_m, self.max_heading_rad = float(max_distance_m), float(max_heading_rad)
        self.match_margin_m, self.heading_sigma_rad = float(match_margin_m), float(heading_sigma_rad)
        self.lookahead_s, self.merge_distance_m = float(lookahead_s), float(merge_distance_m)
        self.dedupe_m, self.sigma = float(dedupe_m), float(sigma)
        self.vector_map = vector_map or VectorMapConfig()
        self.stats: Counter[str] = Counter()

    def predict(self, batch: Batch) -> Prediction:
        """Predict (B, k, FUTURE_STEPS, 5) trajectories for the targets of ``batch``.

        Raises:
            DataError: The batch carries no vector map (build it with ``vector_map=...``).
        """
        if (
            batch.map_polylines is None
            or batch.map_points_valid is None
            or batch.map_types is None
            or batch.map_mask is None
        ):
            raise DataError(
                "lane_following needs the vector map in the batch (Batch.map_*): build the windows "
                "with WindowDataset(..., vector_map=VectorMapConfig()) or make_sample(vector_map=...)"
            )
        hist = target_history(batch)
        omega = CTRV().yaw_rate(batch).cpu().numpy()
        cv = ConstantVelocity().predict(batch).trajs[:, 0, :, :2].double().cpu().numpy()
        pos = hist.position.cpu().numpy()
        speed = hist.velocity.norm(dim=-1).cpu().numpy()
        gap = hist.steps_since.cpu().numpy()
        maps = [
            batch.map_polylines.cpu().numpy(),
            batch.map_points_valid.cpu().numpy(),
            batch.map_types.cpu().numpy(),
            batch.map_mask.cpu().numpy(),
        ]
        succ = batch.map_successors.cpu().numpy() if batch.map_successors is not None else None
        b = batch.batch_size
        mu = np.zeros((b, self.k, FUTURE_STEPS, 2))
        probs = np.zeros((b, self.k))
        for i in range(b):
            lanes = maps[3][i] & np.isin(maps[2][i], list(CENTRELINE_TYPES))
            routes: list[tuple[float, NDArray]] = []
            if not lanes.any():
                self.stats["constant velocity: no lane in the crop"] += 1
            else:
                succ_i = succ[i] if succ is not None else np.full((len(lanes), 1), -1)
                routes = self._routes(pos[i], float(speed[i]), int(gap[i]), float(omega[i]),
                                      maps[0][i], maps[1][i], lanes, succ_i)  # fmt: skip
                if not routes:
                    self.stats["constant velocity: no lane matched"] += 1
            if routes:
                self.stats["lane matched"] += 1
                best = sorted(routes, key=lambda r: -r[0])[: self.k]
                weights = np.array([w for w, _ in best])
                for j in range(self.k):
                    mu[i, j] = best[j if j < len(best) else 0][1]
                probs[i, : len(best)] = weights / weights.sum()
            else:
                mu[i] = cv[i][None]
                probs[i, 0] = 1.0
        device = batch.agents_past.device
        trajs = torch.zeros((b, self.k, FUTURE_STEPS, 5), dtype=torch.float32)
        trajs[..., 0:2] = torch.from_numpy(mu).float()
        trajs[..., 2:4] = self.sigma
        trajs = trajs.to(device)
        return Prediction(
            trajs=trajs,
            probs=torch.from_numpy(probs).float().to(device),
            goals=trajs[:, :, -1, 0:2].clone(),
        )

    def _routes(
        self,
        position: NDArray,
        speed: float,
        gap: int,
        omega: float,
        points: NDArray,
        valid: NDArray,
        lanes: NDArray,
        successors: NDArray,
    ) -> list[tuple[float, NDArray]]:
        """(weight, (FUTURE_STEPS, 2) trajectory) of every distinct route from the target's matches."""
        matches = self._matches(position, points, valid, lanes)
        distances = speed * (gap + np.arange(1, FUTURE_STEPS + 1)) * DT
        need = float(distances[-1]) + 1.0
        found: list[tuple[float, NDArray]] = []
        for match in matches:
            for path in _walk(match, points, valid, lanes, successors, need, MAX_ROUTES - len(found)):
                traj = _drive(path, position, distances, self.merge_distance_m)
                found.append((self._agreement(path, speed, omega), traj))
            if len(found) >= MAX_ROUTES:
                break
        kept: list[tuple[float, NDArray]] = []
        for weight, traj in sorted(found, key=lambda r: -r[0]):
            if all(np.linalg.norm(traj - other, axis=1).max() >= self.dedupe_m for _, other in kept):
                kept.append((weight, traj))
        return kept

    def _matches(self, position: NDArray, points: NDArray, valid: NDArray, lanes: NDArray) -> list[_Match]:
        """Candidate pieces within the distance and heading limits, then within the margin of the best."""
        pairs = valid[:, :-1] & valid[:, 1:] & lanes[:, None]  # (M, P-1) usable segments
        a, b = points[:, :-1], points[:, 1:]
        seg = b - a
        length2 = (seg**2).sum(-1)
        t = np.clip(((position - a) * seg).sum(-1) / np.maximum(length2, 1e-12), 0.0, 1.0)
        closest = a + t[..., None] * seg
        dist = np.linalg.norm(closest - position, axis=-1)
        heading = np.arctan2(seg[..., 1], seg[..., 0])
        ok = pairs & (length2 > 1e-12) & (dist <= self.max_distance_m)
        ok &= np.abs(wrap_angle(heading)) <= self.max_heading_rad
        dist = np.where(ok, dist, np.inf)
        best_seg = dist.argmin(axis=1)
        best = dist[np.arange(len(dist)), best_seg]
        rows = np.flatnonzero(np.isfinite(best))
        if len(rows) == 0:
            return []
        limit = best[rows].min() + self.match_margin_m
        rows = rows[best[rows] <= limit]
        rows = rows[np.argsort(best[rows], kind="stable")]
        return [_Match(int(r), closest[r, best_seg[r]], float(best[r]), int(best_seg[r])) for r in rows]

    def _agreement(self, path: NDArray, speed: float, omega: float) -> float:
        """Heading-agreement weight of a route (module docstring, step 3)."""
        d0 = float(wrap_angle(np.asarray(_heading_at(path, 0.0))))
        ahead = speed * self.lookahead_s
        d1 = float(wrap_angle(np.asarray(_heading_at(path, ahead) - omega * self.lookahead_s)))
        return float(np.exp(-(d0**2 + d1**2) / (2 * self.heading_sigma_rad**2)))


def _walk(
    match: _Match,
    points: NDArray,
    valid: NDArray,
    lanes: NDArray,
    successors: NDArray,
    need: float,
    budget: int,
) -> list[NDArray]:
    """Route polylines (R, 2) from the match point, one per branch of the lane graph, each at least
    ``need`` metres long (dead ends extended straight)."""
    rest = points[match.piece][match.start + 1 :][valid[match.piece][match.start + 1 :]]
    start = np.concatenate((match.point[None], rest))
    out: list[NDArray] = []
    stack: list[tuple[list[NDArray], frozenset[int], int]] = [
        ([start], frozenset({match.piece}), match.piece)
    ]
    while stack and len(out) < budget:
        parts, seen, piece = stack.pop()
        path = np.concatenate(parts)
        if _length(path) >= need:
            out.append(path)
            continue
        nexts = [int(j) for j in successors[piece] if j >= 0 and lanes[j] and int(j) not in seen]
        nexts = [j for j in nexts if valid[j].sum() >= 2]
        if not nexts:
            out.append(_extend(path, need))
            continue
        for j in reversed(nexts):
            stack.append(([*parts, points[j][valid[j]]], seen | {j}, j))
    return out


def _length(path: NDArray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0


def _extend(path: NDArray, need: float) -> NDArray:
    """Continue a path straight along its last direction until it is ``need`` metres long."""
    short = need - _length(path)
    if short <= 0:
        return path
    direction = _last_direction(path)
    return np.concatenate((path, path[-1:] + direction * (short + 1.0)))


def _last_direction(path: NDArray) -> NDArray:
    steps = np.diff(path, axis=0)
    for step in steps[::-1]:
        n = float(np.linalg.norm(step))
        if n > 1e-9:
            return step / n
    return np.array([1.0, 0.0])


def _arc(path: NDArray) -> tuple[NDArray, NDArray]:
    """Deduplicated path and its cumulative arc length."""
    keep = np.ones(len(path), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(path, axis=0), axis=1) > 1e-9
    path = path[keep]
    return path, np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))))


def _heading_at(path: NDArray, s: float) -> float:
    """Direction (radians) of the path's segment at arc length ``s``."""
    path, arc = _arc(path)
    if len(path) < 2:
        return 0.0
    k = int(np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(path) - 2))
    d = path[k + 1] - path[k]
    return float(np.arctan2(d[1], d[0]))


def _drive(path: NDArray, position: NDArray, distances: NDArray, merge_m: float) -> NDArray:
    """Positions (T, 2) at arc lengths ``distances`` along ``path``, plus the target's lateral offset
    from the path's start, fading to 0 over ``merge_m`` metres driven."""
    path, arc = _arc(path)
    if len(path) < 2:
        return np.repeat(position[None], len(distances), axis=0)
    s = np.clip(distances, 0.0, arc[-1])
    xy = np.stack((np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])), axis=1)
    k = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(path) - 2)
    tangent = path[k + 1] - path[k]
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.stack((-tangent[:, 1], tangent[:, 0]), axis=1)
    t0 = path[1] - path[0]
    t0 = t0 / np.linalg.norm(t0)
    offset = position - path[0]
    lateral = float(-t0[1] * offset[0] + t0[0] * offset[1])
    fade = np.clip(1.0 - distances / merge_m, 0.0, 1.0)
    return xy + normal * (lateral * fade)[:, None]
