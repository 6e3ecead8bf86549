"""Joint-world assembly: turn per-agent multimodal predictions into S scene-level joint futures.

The paper (Sec. V-D, "Multi-agent Trajectory Prediction") builds S = 6 *worlds*, each holding one
mode of every agent, by a sequence of one-to-one assignments: agents are taken one at a time, and
agent i's K modes are matched to the S worlds by the Hungarian algorithm
(``scipy.optimize.linear_sum_assignment``) on the cost

    C_i(s, k) = w_prob c_prob(i, k) + w_pair c_pair(i, k; T_s) + w_ego c_ego(i, k) + w_reg c_reg(i, k)

where T_s is the set of trajectories already placed in world s (updated after every agent). Our
terms (the paper gives their roles, not their formulas, except the proximity rule's d_th and L):

* ``c_prob = -log p_ik``, with p renormalised per agent to sum to 1 and floored at ``prob_floor``;
* ``c_pair``: the number of trajectories already in world s that mode k stays closer than
  ``pair_distance_m`` to for at least ``pair_steps`` consecutive steps (the NodeCR rule of
  :mod:`bevtraj.eval.scene_metrics`, d_th = 1.6 m, L = 2);
* ``c_ego`` (only when an ego future is given): 1 if mode k is in such sustained proximity to the
  ego's future, else 0. Pass a planned or predicted ego future, never the ground truth, when the
  worlds are to be evaluated;
* ``c_reg``, the paper's "lightweight motion regulariser": the mean acceleration magnitude of the
  mode (second differences over ``dt``) divided by ``reg_accel_mps2``, which steers the choice of
  the S kept modes (when K > S) away from kinematically erratic ones;
* a deterministic tie-break, ``tie_eps * (s - r_k)^2`` with r_k the probability rank of mode k,
  which among otherwise equal-cost assignments puts the r-th most probable mode into world r (so
  the first agent's worlds are ordered by probability). It is far below every real cost difference.

Only c_pair depends on the world; the other terms decide *which* S of the K modes are kept. Agents
are processed in ``order``: ``"max_prob"`` (most confident agent first, its ranking fixing the
worlds; ties by index), ``"ego_distance"`` (agents whose most probable mode comes closest to the
ego future first; needs the ego future) or ``"index"``. World probabilities are the product of the
chosen modes' probabilities, renormalised over the S worlds.

Two helpers serve the scene-level protocol (:mod:`bevtraj.eval.scene_eval`): :func:`independent_worlds`
is the naive assembly the paper compares against ("before matching": world s holds every agent's
s-th most probable mode), and :func:`repeat_modes` lets a predictor with fewer than S modes fill S
worlds (its modes repeated cyclically, each copy with an equal share of the mode's probability).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from scipy.optimize import linear_sum_assignment

from bevtraj.conventions import DT
from bevtraj.eval.scene_metrics import (
    NODE_COLLISION_STEPS,
    NODE_COLLISION_THRESHOLD_M,
    has_sustained_proximity,
)
from bevtraj.eval.topk import rank_modes

AgentOrder = Literal["max_prob", "ego_distance", "index"]
AGENT_ORDERS: tuple[str, ...] = get_args(AgentOrder)


@dataclass(frozen=True)
class WorldAssemblyConfig:
    """Weights and thresholds of the joint-world assignment (see the module docstring).

    Attributes:
        num_worlds: S, the number of joint worlds (paper: 6).
        w_prob: weight of -log p.
        w_pair: weight of each sustained proximity to a trajectory already in the world. At 10 one
            conflict outweighs a probability ratio of up to e^10 (~2e4) between two modes, so a
            conflict-free placement is chosen whenever one exists among the kept modes.
        w_ego: weight of sustained proximity to the ego future (used only when one is given).
        w_reg: weight of the motion regulariser.
        pair_distance_m: d_th of the proximity rule (paper: 1.6 m; strict ``<``).
        pair_steps: L of the proximity rule (paper: 2 consecutive steps).
        ego_distance_m: d_th for the ego term.
        prob_floor: probabilities are floored here before the log.
        reg_accel_mps2: acceleration that costs 1 in c_reg.
        dt: step length in seconds (10 Hz).
        tie_eps: weight of the deterministic rank tie-break (0 disables it).
        order: the agent processing order, one of ``AGENT_ORDERS``.
    """

    num_worlds: int = 6
    w_prob: float = 1.0
    w_pair: float = 10.0
    w_ego: float = 10.0
    w_reg: float = 0.1
    pair_distance_m: float = NODE_COLLISION_THRESHOLD_M
    pair_steps: int = NODE_COLLISION_STEPS
    ego_distance_m: float = NODE_COLLISION_THRESHOLD_M
    prob_floor: float = 1e-6
    reg_accel_mps2: float = 3.0
    dt: float = DT
    tie_eps: float = 1e-9
    order: AgentOrder = "max_prob"

    def __post_init__(self) -> None:
        for name in ("num_worlds", "pair_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"WorldAssemblyConfig.{name}: must be an integer >= 1, got {value!r}")
        for name in ("w_prob", "w_pair", "w_ego", "w_reg", "tie_eps"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"WorldAssemblyConfig.{name}: must be a finite number >= 0, got {value!r}")
        for name in ("pair_distance_m", "ego_distance_m", "reg_accel_mps2", "dt"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(
                    f"WorldAssemblyConfig.{name}: must be a positive finite number, got {value!r}"
                )
        if not (0.0 < self.prob_floor < 1.0):
            raise ValueError(f"WorldAssemblyConfig.prob_floor: must lie in (0, 1), got {self.prob_floor!r}")
        if self.order not in AGENT_ORDERS:
            raise ValueError(f"WorldAssemblyConfig.order: expected one of {AGENT_ORDERS}, got {self.order!r}")


@dataclass(frozen=True)
class JointWorlds:
    """S joint worlds of a scene.

    Attributes:
        trajs: (A, S, T, 2) agent a's trajectory in world s (the layout of av2's ``compute_world_*``).
        modes: (A, S) int64, the mode of agent a placed in world s (distinct per agent).
        probs: (S,) world probabilities (product of the chosen modes' probabilities, renormalised).
        order: (A,) int64, the agents in the order they were assigned.
    """

    trajs: np.ndarray
    modes: np.ndarray
    probs: np.ndarray
    order: np.ndarray


def assemble_worlds(
    trajs: np.ndarray,
    probs: np.ndarray,
    ego_future: np.ndarray | None = None,
    config: WorldAssemblyConfig | None = None,
) -> JointWorlds:
    """Assemble S joint worlds by sequential min-cost assignment of every agent's modes.

    Args:
        trajs: (A, K, T, 2) every agent's K predicted modes in one common frame (metres), K >= S.
        probs: (A, K) non-negative mode probabilities or scores (renormalised per agent).
        ego_future: optional (T, 2) ego future in the same frame, for c_ego and ``"ego_distance"``.
        config: weights, thresholds and order; default :class:`WorldAssemblyConfig`.

    Returns:
        The :class:`JointWorlds`.

    Raises:
        ValueError: on bad shapes or values, K < S, an agent whose probabilities sum to 0, or
            ``order="ego_distance"`` without an ego future.
    """
    cfg = config or WorldAssemblyConfig()
    t, p, ego = _validated(trajs, probs, ego_future, cfg.num_worlds)
    unary = unary_costs(t, p, ego, cfg)  # (A, K)
    ranks = np.argsort(rank_modes(p, "argoverse"), axis=1)  # rank of every mode, 0 = most probable
    order = agent_order(t, p, ego, cfg.order)
    n_agents = t.shape[0]
    s_idx = np.arange(cfg.num_worlds)
    modes = np.zeros((n_agents, cfg.num_worlds), dtype=np.int64)
    placed: list[np.ndarray] = []  # (S, T, 2) per assigned agent
    for agent in order:
        conflicts = pair_conflicts(t[agent], placed, cfg)  # (S, K)
        cost = (
            unary[agent][None, :]
            + cfg.w_pair * conflicts
            + cfg.tie_eps * np.square(s_idx[:, None] - ranks[agent][None, :])
        )
        modes[agent] = assign_modes(cost)
        placed.append(t[agent, modes[agent]])
    world_trajs = np.take_along_axis(t, modes[:, :, None, None], axis=1)
    log_p = np.log(np.maximum(np.take_along_axis(p, modes, axis=1), cfg.prob_floor)).sum(axis=0)
    world_p = np.exp(log_p - log_p.max())
    return JointWorlds(
        trajs=world_trajs,
        modes=modes,
        probs=world_p / world_p.sum(),
        order=np.asarray(order, dtype=np.int64),
    )


def independent_worlds(trajs: np.ndarray, probs: np.ndarray, num_worlds: int = 6) -> JointWorlds:
    """The naive joint worlds: world s holds every agent's s-th most probable mode (no matching).

    Args:
        trajs: (A, K, T, 2) every agent's modes in one common frame, K >= S.
        probs: (A, K) non-negative mode probabilities (renormalised per agent).
        num_worlds: S.

    Returns:
        :class:`JointWorlds` (``order`` is the agent index order).

    Raises:
        ValueError: as :func:`assemble_worlds`.
    """
    t, p, _ = _validated(trajs, probs, None, num_worlds)
    modes = rank_modes(p, "argoverse")[:, :num_worlds].astype(np.int64)  # (A, S)
    world_trajs = np.take_along_axis(t, modes[:, :, None, None], axis=1)
    log_p = np.log(np.maximum(np.take_along_axis(p, modes, axis=1), 1e-300)).sum(axis=0)
    world_p = np.exp(log_p - log_p.max())
    return JointWorlds(world_trajs, modes, world_p / world_p.sum(), np.arange(t.shape[0], dtype=np.int64))


def repeat_modes(trajs: np.ndarray, probs: np.ndarray, num_worlds: int) -> tuple[np.ndarray, np.ndarray]:
    """At least S modes per agent: fewer are repeated cyclically, sharing each mode's probability.

    Args:
        trajs: (A, K, T, 2) modes.
        probs: (A, K) probabilities.
        num_worlds: S.

    Returns:
        ``(trajs, probs)`` unchanged when K >= S, else (A, S, T, 2) and (A, S) where copy j is mode
        ``j % K`` with probability ``p_k / (number of copies of k)``.
    """
    k = trajs.shape[1]
    if k >= num_worlds:
        return trajs, probs
    idx = np.arange(num_worlds) % k
    copies = np.bincount(idx, minlength=k)
    return trajs[:, idx], probs[:, idx] / copies[idx]


def assign_modes(cost: np.ndarray) -> np.ndarray:
    """Minimum-cost one-to-one assignment of modes to worlds (Hungarian algorithm).

    Args:
        cost: (S, K) cost of putting mode k into world s, S <= K, finite.

    Returns:
        (S,) int64: the mode placed in each world (distinct).

    Raises:
        ValueError: if ``cost`` is not a finite (S, K) array with S <= K.
    """
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2 or c.shape[0] > c.shape[1] or c.shape[0] == 0:
        raise ValueError(f"cost: expected shape (S, K) with 1 <= S <= K, got {c.shape}")
    if not np.isfinite(c).all():
        raise ValueError("cost: contains NaN or inf")
    rows, cols = linear_sum_assignment(c)
    out = np.empty(c.shape[0], dtype=np.int64)
    out[rows] = cols
    return out


def unary_costs(
    trajs: np.ndarray, probs: np.ndarray, ego_future: np.ndarray | None, config: WorldAssemblyConfig
) -> np.ndarray:
    """The world-independent part of the cost, ``w_prob c_prob + w_ego c_ego + w_reg c_reg``.

    Args:
        trajs: (A, K, T, 2) validated float64 modes.
        probs: (A, K) probabilities, each row summing to 1.
        ego_future: optional (T, 2) ego future.
        config: the weights.

    Returns:
        (A, K) float64 costs.
    """
    cost = config.w_prob * -np.log(np.maximum(probs, config.prob_floor))
    if ego_future is not None and config.w_ego > 0:
        near_ego = has_sustained_proximity(trajs, ego_future, config.ego_distance_m, config.pair_steps)
        cost = cost + config.w_ego * near_ego
    if config.w_reg > 0 and trajs.shape[2] >= 3:
        accel = np.linalg.norm(np.diff(trajs, n=2, axis=2), axis=-1) / config.dt**2  # (A, K, T-2)
        cost = cost + config.w_reg * accel.mean(axis=-1) / config.reg_accel_mps2
    return cost


def pair_conflicts(modes: np.ndarray, placed: list[np.ndarray], config: WorldAssemblyConfig) -> np.ndarray:
    """c_pair: per world and mode, how many placed trajectories the mode stays too close to.

    Args:
        modes: (K, T, 2) one agent's modes.
        placed: per already-assigned agent, its (S, T, 2) trajectories in the S worlds.
        config: ``pair_distance_m`` and ``pair_steps``.

    Returns:
        (S, K) float64 counts.
    """
    out = np.zeros((config.num_worlds, modes.shape[0]), dtype=np.float64)
    for other in placed:
        # (S, 1, T, 2) against (1, K, T, 2) -> (S, K)
        out += has_sustained_proximity(other[:, None], modes[None], config.pair_distance_m, config.pair_steps)
    return out


def agent_order(
    trajs: np.ndarray, probs: np.ndarray, ego_future: np.ndarray | None, order: AgentOrder
) -> list[int]:
    """The order in which agents are assigned (see the module docstring).

    Args:
        trajs: (A, K, T, 2) modes.
        probs: (A, K) probabilities.
        ego_future: optional (T, 2) ego future (required by ``"ego_distance"``).
        order: one of ``AGENT_ORDERS``.

    Returns:
        The A agent indices in processing order.
    """
    n_agents = trajs.shape[0]
    if order == "index":
        return list(range(n_agents))
    if order == "max_prob":
        return [int(i) for i in np.argsort(-probs.max(axis=1), kind="stable")]
    if order == "ego_distance":
        if ego_future is None:
            raise ValueError("ego_future: required by order='ego_distance'")
        best = rank_modes(probs, "argoverse")[:, 0]
        top = trajs[np.arange(n_agents), best]  # (A, T, 2)
        closest = np.linalg.norm(top - ego_future[None], axis=-1).min(axis=-1)
        return [int(i) for i in np.argsort(closest, kind="stable")]
    raise ValueError(f"order: expected one of {AGENT_ORDERS}, got {order!r}")


def _validated(
    trajs: object, probs: object, ego_future: object | None, num_worlds: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    t = np.asarray(trajs)
    if t.dtype == np.bool_ or not (np.issubdtype(t.dtype, np.floating) or np.issubdtype(t.dtype, np.integer)):
        raise ValueError(f"trajs: expected a real numeric array, got dtype {t.dtype}")
    if t.ndim != 4 or t.shape[-1] != 2 or 0 in t.shape:
        raise ValueError(f"trajs: expected shape (A, K, T, 2) with A, K, T >= 1, got {t.shape}")
    t = t.astype(np.float64, copy=False)
    n_agents, k, steps, _ = t.shape
    if k < num_worlds:
        raise ValueError(f"trajs: {k} modes per agent, fewer than the {num_worlds} worlds to fill")
    if not np.isfinite(t).all():
        raise ValueError("trajs: contains NaN or inf")
    p = np.asarray(probs, dtype=np.float64)
    if p.shape != (n_agents, k):
        raise ValueError(f"probs: expected shape (A, K) = {(n_agents, k)} to match trajs, got {p.shape}")
    if not np.isfinite(p).all() or (p < 0).any():
        raise ValueError("probs: must be finite and non-negative")
    total = p.sum(axis=1, keepdims=True)
    if (total <= 0).any():
        raise ValueError(
            f"probs: agent {int(np.flatnonzero(total[:, 0] <= 0)[0])} has probabilities summing to 0"
        )
    ego: np.ndarray | None = None
    if ego_future is not None:
        ego = np.asarray(ego_future, dtype=np.float64)
        if ego.shape != (steps, 2):
            raise ValueError(f"ego_future: expected shape (T, 2) = {(steps, 2)}, got {ego.shape}")
        if not np.isfinite(ego).all():
            raise ValueError("ego_future: contains NaN or inf")
    return t, p / total, ego
