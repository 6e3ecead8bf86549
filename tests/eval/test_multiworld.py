"""Joint-world assembly: optimality against brute force, collision avoidance, ego and regulariser."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from bevtraj.eval.multiworld import (
    WorldAssemblyConfig,
    agent_order,
    assemble_worlds,
    assign_modes,
    independent_worlds,
    repeat_modes,
)
from bevtraj.eval.scene_metrics import node_collisions


def _brute_force(cost: np.ndarray) -> tuple[float, tuple[int, ...]]:
    """Best injective mode-per-world map by enumerating every one."""
    n_worlds, k = cost.shape
    best = min(
        itertools.permutations(range(k), n_worlds), key=lambda m: sum(cost[s, m[s]] for s in range(n_worlds))
    )
    return float(sum(cost[s, best[s]] for s in range(n_worlds))), best


def _ref_sustained(a: np.ndarray, b: np.ndarray, d_th: float, min_steps: int) -> bool:
    run = 0
    for t in range(a.shape[0]):
        run = run + 1 if math.dist(a[t], b[t]) < d_th else 0
        if run >= min_steps:
            return True
    return False


def _ref_cost(
    agent: int,
    trajs: np.ndarray,
    probs: np.ndarray,
    placed: list[np.ndarray],
    ego: np.ndarray | None,
    cfg: WorldAssemblyConfig,
) -> np.ndarray:
    """The documented cost, written out with loops."""
    _, k, steps, _ = trajs.shape
    p = probs[agent] / probs[agent].sum()
    ranks = {mode: r for r, mode in enumerate(sorted(range(k), key=lambda m: (-p[m], m)))}
    cost = np.zeros((cfg.num_worlds, k))
    for s in range(cfg.num_worlds):
        for m in range(k):
            mode = trajs[agent, m]
            c = cfg.w_prob * -math.log(max(p[m], cfg.prob_floor))
            for other in placed:
                c += cfg.w_pair * _ref_sustained(mode, other[s], cfg.pair_distance_m, cfg.pair_steps)
            if ego is not None:
                c += cfg.w_ego * _ref_sustained(mode, ego, cfg.ego_distance_m, cfg.pair_steps)
            acc = [
                math.hypot(*(mode[t + 1] - 2 * mode[t] + mode[t - 1])) / cfg.dt**2
                for t in range(1, steps - 1)
            ]
            c += cfg.w_reg * (sum(acc) / len(acc)) / cfg.reg_accel_mps2
            c += cfg.tie_eps * (s - ranks[m]) ** 2
            cost[s, m] = c
    return cost


@pytest.mark.parametrize(("n_worlds", "k"), [(3, 3), (4, 4), (3, 4), (2, 4)])
def test_assign_modes_equals_brute_force(n_worlds: int, k: int) -> None:
    rng = np.random.default_rng(n_worlds * 10 + k)
    for _ in range(25):
        cost = rng.uniform(0, 5, size=(n_worlds, k))
        total, best = _brute_force(cost)
        modes = assign_modes(cost)
        assert tuple(modes.tolist()) == best
        assert cost[np.arange(n_worlds), modes].sum() == pytest.approx(total)


@pytest.mark.parametrize(("n_worlds", "k"), [(3, 3), (4, 4), (3, 4)])
def test_every_agent_step_is_optimal_for_the_documented_cost(n_worlds: int, k: int) -> None:
    rng = np.random.default_rng(k + 7 * n_worlds)
    cfg = WorldAssemblyConfig(num_worlds=n_worlds)
    steps = 5
    n_conflicts = 0
    for trial in range(6):
        n_agents = 3
        # Agents crowded into a few metres, so that many mode pairs are in sustained proximity.
        start = rng.uniform(-2, 2, size=(n_agents, k, 1, 2))
        trajs = start + np.cumsum(rng.normal(0, 0.4, size=(n_agents, k, steps, 2)), axis=2)
        probs = rng.dirichlet(np.ones(k), size=n_agents)
        ego = rng.uniform(-1, 1, size=(steps, 2)) if trial % 2 else None
        worlds = assemble_worlds(trajs, probs, ego, cfg)
        assert sorted(worlds.order.tolist()) == list(range(n_agents))
        placed: list[np.ndarray] = []
        for agent in worlds.order:
            cost = _ref_cost(int(agent), trajs, probs, placed, ego, cfg)
            total, _ = _brute_force(cost)
            chosen = worlds.modes[agent]
            assert len(set(chosen.tolist())) == n_worlds
            assert cost[np.arange(n_worlds), chosen].sum() == pytest.approx(total, abs=1e-9)
            n_conflicts += sum(
                _ref_sustained(trajs[agent, m], other[s], 1.6, 2)
                for other in placed
                for s in range(n_worlds)
                for m in range(k)
            )
            placed.append(trajs[agent, chosen])
        np.testing.assert_array_equal(worlds.trajs, trajs[np.arange(n_agents)[:, None], worlds.modes])
    assert n_conflicts > 0  # the scenes did exercise the pair term


def _parallel_modes(offset_y: float, k: int, steps: int = 6) -> np.ndarray:
    """k straight modes along x, 10 m apart in y."""
    t = np.arange(1, steps + 1, dtype=np.float64)
    return np.stack([np.stack([t, np.full(steps, 10.0 * m + offset_y)], axis=-1) for m in range(k)])


def test_colliding_mode_pairs_are_separated() -> None:
    # Mode m of agent 0 overlaps mode m of agent 1 (0.5 m apart, every step): putting the modes into
    # the worlds by probability rank (the naive choice) makes every world collide.
    trajs = np.stack([_parallel_modes(0.0, 3), _parallel_modes(0.5, 3)])
    probs = np.array([[0.5, 0.3, 0.2], [0.6, 0.3, 0.1]])
    naive = assemble_worlds(trajs, probs, config=WorldAssemblyConfig(num_worlds=3, w_pair=0.0))
    assert node_collisions(naive.trajs).any(axis=(0, 2)).all()
    worlds = assemble_worlds(trajs, probs, config=WorldAssemblyConfig(num_worlds=3))
    assert not node_collisions(worlds.trajs).any()
    assert worlds.order.tolist() == [1, 0]  # agent 1 is the most confident
    assert worlds.modes[1].tolist() == [0, 1, 2]  # the first agent's worlds follow its ranking


def test_conflict_free_worlds_whenever_they_exist() -> None:
    rng = np.random.default_rng(11)
    cfg = WorldAssemblyConfig(num_worlds=4)
    found = 0
    for _ in range(40):
        # Two agents, 4 modes each; each mode pair overlaps (0.3 m, all steps) with probability 0.4.
        overlap = rng.random((4, 4)) < 0.4
        base = _parallel_modes(0.0, 4)
        other = np.empty_like(base)
        for j in range(4):
            partners = np.flatnonzero(overlap[:, j])
            # A mode of agent 1 placed on top of several agent-0 modes is impossible with straight
            # lines 10 m apart, so give each agent-1 mode at most one partner.
            partner = partners[0] if partners.size else None
            other[j] = base[partner] + [0.0, 0.3] if partner is not None else base[j] + [0.0, 5.0]
        trajs = np.stack([base, other])
        probs = rng.dirichlet(np.ones(4), size=2)
        clash = np.array([[_ref_sustained(base[i], other[j], 1.6, 2) for j in range(4)] for i in range(4)])
        feasible = any(
            not any(clash[i, perm[i]] for i in range(4)) for perm in itertools.permutations(range(4))
        )
        worlds = assemble_worlds(trajs, probs, config=cfg)
        if feasible:
            found += 1
            assert not node_collisions(worlds.trajs).any()
    assert found >= 10


def test_ego_term_drops_modes_that_run_into_the_ego() -> None:
    modes = _parallel_modes(0.0, 3)  # y = 0, 10, 20
    trajs = modes[None]
    probs = np.array([[0.5, 0.3, 0.2]])
    ego = modes[0] + [0.0, 0.8]  # the ego drives next to mode 0
    cfg = WorldAssemblyConfig(num_worlds=2)
    assert sorted(assemble_worlds(trajs, probs, None, cfg).modes[0].tolist()) == [0, 1]
    assert sorted(assemble_worlds(trajs, probs, ego, cfg).modes[0].tolist()) == [1, 2]
    no_ego_weight = WorldAssemblyConfig(num_worlds=2, w_ego=0.0)
    assert sorted(assemble_worlds(trajs, probs, ego, no_ego_weight).modes[0].tolist()) == [0, 1]


def test_motion_regulariser_drops_an_erratic_mode() -> None:
    modes = _parallel_modes(0.0, 3)
    modes[0, 1::2, 1] += 1.0  # zig-zag: 2 m / 0.01 s^2 = 200 m/s^2 every step
    probs = np.full((1, 3), 1.0 / 3.0)
    assert sorted(assemble_worlds(modes[None], probs, config=WorldAssemblyConfig(num_worlds=2)).modes[0]) == [
        1,
        2,
    ]
    plain = WorldAssemblyConfig(num_worlds=2, w_reg=0.0)
    assert sorted(assemble_worlds(modes[None], probs, config=plain).modes[0].tolist()) == [0, 1]


def test_world_probabilities_are_renormalised_products() -> None:
    trajs = np.stack([_parallel_modes(0.0, 2), _parallel_modes(100.0, 2)])
    probs = np.array([[0.8, 0.2], [0.3, 0.7]])
    worlds = assemble_worlds(trajs, probs, config=WorldAssemblyConfig(num_worlds=2))
    raw = np.array([probs[0, worlds.modes[0, s]] * probs[1, worlds.modes[1, s]] for s in range(2)])
    np.testing.assert_allclose(worlds.probs, raw / raw.sum())
    assert worlds.modes[0].tolist() == [0, 1]  # agent 0 (0.8) goes first and fixes the ranking


def test_agent_orders() -> None:
    trajs = np.stack([_parallel_modes(30.0, 2), _parallel_modes(1.0, 2), _parallel_modes(-30.0, 2)])
    probs = np.array([[0.6, 0.4], [0.5, 0.5], [0.9, 0.1]])
    ego = _parallel_modes(0.0, 1)[0]
    assert agent_order(trajs, probs, ego, "max_prob") == [2, 0, 1]
    assert agent_order(trajs, probs, ego, "index") == [0, 1, 2]
    # The most probable modes: agent 0 at y = 30, agent 1 at y = 1 (tie -> mode 0), agent 2 at y = -30.
    assert agent_order(trajs, probs, ego, "ego_distance") == [1, 0, 2]
    with pytest.raises(ValueError, match="ego_future: required"):
        assemble_worlds(trajs, probs, None, WorldAssemblyConfig(num_worlds=2, order="ego_distance"))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"num_worlds": 0},
        {"pair_steps": 1.5},
        {"w_pair": -1.0},
        {"w_prob": float("nan")},
        {"pair_distance_m": 0.0},
        {"prob_floor": 1.0},
        {"order": "random"},
    ],
)
def test_config_is_validated(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError, match="WorldAssemblyConfig"):
        WorldAssemblyConfig(**kwargs)  # type: ignore[arg-type]


def test_defaults_follow_the_paper() -> None:
    cfg = WorldAssemblyConfig()
    assert (cfg.num_worlds, cfg.pair_distance_m, cfg.pair_steps) == (6, 1.6, 2)


@pytest.mark.parametrize(
    ("trajs", "probs", "ego", "message"),
    [
        (np.zeros((2, 3, 4, 2)), np.ones((2, 3)), None, "fewer than the 6 worlds"),
        (np.zeros((2, 6, 4)), np.ones((2, 6)), None, "trajs: expected shape"),
        (np.zeros((2, 6, 4, 2)), np.ones((2, 5)), None, "probs: expected shape"),
        (np.zeros((2, 6, 4, 2)), np.zeros((2, 6)), None, "summing to 0"),
        (np.zeros((2, 6, 4, 2)), -np.ones((2, 6)), None, "non-negative"),
        (np.zeros((2, 6, 4, 2)), np.ones((2, 6)), np.zeros((3, 2)), "ego_future"),
        (np.full((2, 6, 4, 2), np.nan), np.ones((2, 6)), None, "NaN"),
    ],
)
def test_bad_inputs(trajs: np.ndarray, probs: np.ndarray, ego: np.ndarray | None, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        assemble_worlds(trajs, probs, ego)


def test_assign_modes_rejects_more_worlds_than_modes() -> None:
    with pytest.raises(ValueError, match="S <= K"):
        assign_modes(np.zeros((4, 3)))


def test_independent_worlds_take_the_ranked_modes() -> None:
    rng = np.random.default_rng(3)
    trajs = rng.normal(size=(4, 7, 5, 2))
    probs = rng.random((4, 7))
    worlds = independent_worlds(trajs, probs, num_worlds=6)
    for a in range(4):
        ranked = sorted(range(7), key=lambda k: -probs[a, k])  # distinct random values: no ties
        assert list(worlds.modes[a]) == ranked[:6]
        for s in range(6):
            np.testing.assert_array_equal(worlds.trajs[a, s], trajs[a, ranked[s]])
    expected = np.array(
        [np.prod([probs[a, worlds.modes[a, s]] / probs[a].sum() for a in range(4)]) for s in range(6)]
    )
    np.testing.assert_allclose(worlds.probs, expected / expected.sum())
    with pytest.raises(ValueError, match="fewer than the 6 worlds"):
        independent_worlds(trajs[:, :5], probs[:, :5])


def test_repeat_modes_fills_the_worlds() -> None:
    trajs = np.arange(2 * 2 * 3 * 2, dtype=float).reshape(2, 2, 3, 2)
    probs = np.array([[0.75, 0.25], [0.5, 0.5]])
    t, p = repeat_modes(trajs, probs, 5)
    assert t.shape == (2, 5, 3, 2)
    np.testing.assert_array_equal(t[:, [0, 2, 4]], trajs[:, [0, 0, 0]])
    np.testing.assert_array_equal(t[:, [1, 3]], trajs[:, [1, 1]])
    np.testing.assert_allclose(p[0], [0.25, 0.125, 0.25, 0.125, 0.25])
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    same_t, same_p = repeat_modes(trajs, probs, 2)
    assert same_t is trajs and same_p is probs
    # A single-mode predictor: every world is that mode, so the matched worlds all agree.
    one_t, one_p = repeat_modes(trajs[:, :1], np.ones((2, 1)), 6)
    worlds = assemble_worlds(one_t, one_p)
    assert (worlds.trajs == trajs[:, :1]).all()
