"""Dynamics and road geometry of the embedded world (issue 13): straight roads, route bias towards
going straight, per-scene speed classes, per-driver IDM parameters, the wandering desired speed and
fixed-time traffic lights. Each is checked against an independent computation on the output."""

from __future__ import annotations

import numpy as np
import pytest
import sim_invariants as inv

from bevtraj.conventions import DT, AgentType
from bevtraj.sim import roads
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.parameters import (
    DRIVER_A_MAX,
    DRIVER_B_COMF,
    SIGNAL_ALL_RED_S,
    SIGNAL_AMBER_S,
    SPEED_CLASS_FACTORS,
    SPEED_WANDER,
    SPEED_WANDER_S,
    STRAIGHT_WEIGHT,
)
from bevtraj.sim.traffic.junctions import Signal
from bevtraj.sim.traffic.routes import build_route
from bevtraj.sim.traffic.simulate import draw_speed_factor
from bevtraj.sim.traffic.vehicles import Vehicle, _wander, draw_vehicle
from bevtraj.sim.world import build_world


def _arm_curvature(net: roads.RoadNetwork) -> np.ndarray:
    """|Curvature| (1/m) of every arm centreline, from heading changes of its chords."""
    out = []
    for arm in net.arms:
        d = np.diff(arm.xy, axis=0)
        h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        out.append(np.abs(np.diff(h)) / np.linalg.norm(d[1:], axis=1))
    return np.concatenate(out)


def test_roads_are_straight_without_curves_and_mostly_straight_by_default() -> None:
    base = WorldConfig.preset("tiny").with_updates(layouts=("road", "t_junction", "cross"))
    flat = base.with_updates(p_curve=0.0, p_straight_bend=0.0)
    for seed in range(6):
        net = roads.build_network(np.random.default_rng(seed), flat)
        assert _arm_curvature(net).max() < 1e-3, seed
    kappa = np.concatenate(
        [_arm_curvature(roads.build_network(np.random.default_rng(k), base)) for k in range(20)]
    )
    straight = float((kappa < 1 / 500).mean())
    assert 0.6 < straight < 0.97, straight  # most of the road is straight, some of it curves
    assert kappa.max() > 1 / 160  # and the curves of curve_radius_m are still there


def test_routes_go_straight_through_a_junction_more_often_than_they_turn() -> None:
    cfg = WorldConfig.preset("tiny").with_updates(layouts=("cross",), lanes_per_direction=(1, 1))
    net = roads.build_network(np.random.default_rng(1), cfg)
    lane = next(ln for ln in net.lanes if ln.kind == "arm" and ln.junction == 0)
    turns = {net.lanes[c].turn for c in lane.successors}
    assert turns == {"straight", "left", "right"}
    rng = np.random.default_rng(0)
    kinds = []
    for _ in range(600):
        route = build_route(net, {}, rng, lane, 0.0)
        assert route is not None
        kinds.append(net.lanes[route.junctions[0][0]].turn)
    share = kinds.count("straight") / len(kinds)
    expected = STRAIGHT_WEIGHT / (STRAIGHT_WEIGHT + 2)
    assert abs(share - expected) < 0.06, (share, expected)


def test_speed_class_draw_follows_the_shares() -> None:
    cfg = WorldConfig().with_updates(speed_class_shares=(0.2, 0.3, 0.5))
    rng = np.random.default_rng(0)
    draws = np.array([draw_speed_factor(rng, cfg) for _ in range(3000)])
    for factor, share in zip(SPEED_CLASS_FACTORS, cfg.speed_class_shares, strict=True):
        assert abs(float((draws == factor).mean()) - share) < 0.03


def _moving_speeds(w) -> np.ndarray:
    tr = w.tracks
    rows = np.flatnonzero((tr.types == AgentType.VEHICLE) & ~tr.parked)
    v = np.linalg.norm(np.diff(tr.positions[rows], axis=1), axis=-1) / DT
    ok = tr.valid[rows, 1:] & tr.valid[rows, :-1]
    return v[ok & (v > 1.0)]


def test_arterial_scenes_drive_faster_than_residential_ones() -> None:
    tiny = WorldConfig.preset("tiny").with_updates(layouts=("road",), p_heavy_traffic=0.0)
    slow = tiny.with_updates(speed_class_shares=(1.0, 0.0, 0.0))
    fast = tiny.with_updates(speed_class_shares=(0.0, 0.0, 1.0))
    v_slow = np.concatenate([_moving_speeds(build_world(s, slow)) for s in range(3)])
    v_fast = np.concatenate([_moving_speeds(build_world(s, fast)) for s in range(3)])
    # A residential car wants at most 13.5 * 0.7 m/s (wander adds a little); arterial ones go faster.
    assert np.percentile(v_slow, 99) < 13.5 * 0.7 * (1 + 2.5 * SPEED_WANDER) + 0.5
    assert np.percentile(v_fast, 90) > 14.0
    assert np.median(v_fast) > 1.25 * np.median(v_slow)


def test_drivers_differ_within_their_ranges() -> None:
    rng = np.random.default_rng(0)
    drivers = [draw_vehicle(rng, 1.0) for _ in range(2000)]
    a = np.array([d.a_max for d in drivers])
    b = np.array([d.b_comf for d in drivers])
    lo, hi = min(r[0] for r in DRIVER_A_MAX.values()), max(r[1] for r in DRIVER_A_MAX.values())
    assert lo <= a.min() and a.max() <= hi
    assert (a > 3.0).mean() > 0.05 and (a < 1.5).mean() > 0.03  # brisk cars and laden trucks
    assert DRIVER_B_COMF[0] <= b.min() and b.max() <= DRIVER_B_COMF[1] and b.std() > 0.4


def test_desired_speed_wander_is_a_bounded_slow_process() -> None:
    cars = [Vehicle(-1, 0, (4.5, 1.8, 1.5), 10.0, 2.0, None, 0.0, 0.0) for _ in range(200)]  # type: ignore[arg-type]
    cars[0].ego = True
    rng = np.random.default_rng(0)
    states, moods = [], []
    for _ in range(400):
        _wander(cars, rng)
        states.append([c.wander for c in cars])
        moods.append([c.mood for c in cars])
    x, m = np.array(states)[100:], np.array(moods)
    assert abs(x.std() - 1.0) < 0.1  # stationary standard normal
    lag = int(SPEED_WANDER_S / DT)  # correlation after one time constant: exp(-1)
    corr = np.corrcoef(x[:-lag].ravel(), x[lag:].ravel())[0, 1]
    assert abs(corr - np.exp(-1)) < 0.08, corr
    assert m.min() >= 1 - 2.5 * SPEED_WANDER - 1e-12 and m.max() <= 1 + 2.5 * SPEED_WANDER + 1e-12
    assert m[:, 0].max() <= 1.0 and m[:, 1].max() > 1.05  # the ego never speeds up beyond its plan


def test_signal_cycle() -> None:
    light = Signal((12.0, 20.0), 0.0)
    cycle = 12 + 20 + 2 * (SIGNAL_AMBER_S + SIGNAL_ALL_RED_S)
    t = np.arange(0, 2 * cycle, 0.1) + 0.05
    s0 = [light.state(0, x) for x in t]
    s1 = [light.state(1, x) for x in t]
    assert not any(a == "green" and b == "green" for a, b in zip(s0, s1, strict=True))
    assert s0.count("green") / len(t) == pytest.approx(12 / cycle, abs=0.01)
    assert s1.count("green") / len(t) == pytest.approx(20 / cycle, abs=0.01)
    assert s0.count("amber") / len(t) == pytest.approx(SIGNAL_AMBER_S / cycle, abs=0.01)
    # Phase 1 turns green only after phase 0's amber and the all-red clearance.
    first1 = t[s1.index("green")]
    assert first1 == pytest.approx(12 + SIGNAL_AMBER_S + SIGNAL_ALL_RED_S, abs=0.06)
    both_red = [a == "red" and b == "red" for a, b in zip(s0, s1, strict=True)]
    assert np.mean(both_red) == pytest.approx(2 * SIGNAL_ALL_RED_S / cycle, abs=0.01)


@pytest.fixture(scope="module")
def signalised() -> list:
    cfg = WorldConfig.preset("tiny").with_updates(
        layouts=("t_junction", "cross"),
        p_roundabout=0.0,
        p_stop_sign=0.0,
        p_signal=1.0,
        num_steps=200,
        num_vehicles=(14, 20),
    )
    return [build_world(seed, cfg) for seed in range(4)]


def test_signalised_traffic_keeps_the_invariants(signalised) -> None:
    for w in signalised:
        assert w.tracks.signals.lights, f"seed {w.seed}: no traffic light"
        assert not (p := inv.all_problems(w)), p[:3]


def test_vehicles_stop_at_red_and_cross_on_both_phases(signalised) -> None:
    crossings = [c for w in signalised for c in inv.stop_line_crossings(w)]
    assert len(crossings) > 20
    assert {phase for _j, phase, _a, _t in crossings} == {0, 1}
    waiting = 0
    for w in signalised:
        tr, net, sig = w.tracks, w.network, w.tracks.signals
        for ln in net.lanes:
            if ln.kind != "arm" or ln.junction not in sig.lights:
                continue
            light, phase = sig.lights[ln.junction], sig.phase[ln.successors[0]]
            p, h = ln.xy[-1], float(ln.heading[-1])
            rel = tr.positions - p
            along = rel @ np.array([np.cos(h), np.sin(h)])
            across = rel @ np.array([-np.sin(h), np.cos(h)])
            speed = np.zeros_like(along)
            speed[:, 1:] = np.linalg.norm(np.diff(tr.positions, axis=1), axis=-1) / DT
            near = (
                tr.valid & (along > -12) & (along < 0) & (np.abs(across) < net.lane_width / 2) & (speed < 0.3)
            )
            for _a, t in zip(*np.nonzero(near), strict=True):
                waiting += light.state(phase, t * DT) == "red"
    assert waiting > 50, waiting  # vehicle-steps standing at a red light
