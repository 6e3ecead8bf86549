"""Traffic invariants over many seeds: no overlapping vehicles, vehicles on the road, bounded
acceleration and yaw rate, the ego valid throughout, vehicles entering and leaving only at the
world edge. Also run on seeds of the demo splits that used to crash generation."""

from __future__ import annotations

import numpy as np
import pytest
import sim_invariants as inv

from bevtraj.sim import roads
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.world import build_world

SEEDS = range(8)
ROUNDABOUT_SEEDS = range(5)
REGRESSION_SEEDS = (39, 58, 77, 87, 91, 1_000_004, 1_000_016)
"""Seeds that failed with the demo preset: a route stuck before a closed turn (39, 58, 87:
``Generator.choice`` on no candidates) and lone roads unable to host an ego (77: degenerate road
starting outside the world; 91, 1_000_004, 1_000_016: road missing the map centre)."""


def _roundabout_config() -> WorldConfig:
    tiny = WorldConfig.preset("tiny")
    return tiny.with_updates(
        layouts=("roundabout",), num_steps=150, num_vehicles=(12, 18), p_heavy_traffic=0.5
    )


@pytest.fixture(scope="module")
def roundabouts() -> list:
    return [build_world(seed, _roundabout_config()) for seed in ROUNDABOUT_SEEDS]


@pytest.fixture(scope="module", params=["tiny", "regressions", "roundabouts"])
def worlds(request: pytest.FixtureRequest) -> list:
    if request.param == "tiny":
        tiny = WorldConfig.preset("tiny")
        cfg = tiny.with_updates(num_steps=150, num_vehicles=(10, 16), p_heavy_traffic=0.5)
        return [build_world(seed, cfg) for seed in SEEDS]
    if request.param == "roundabouts":
        return request.getfixturevalue("roundabouts")
    cfg = WorldConfig.preset("demo")
    return [build_world(seed, cfg) for seed in REGRESSION_SEEDS]


def test_no_vehicle_boxes_overlap(worlds) -> None:
    for w in worlds:
        assert not (p := inv.overlap_problems(w)), p[:3]


def test_vehicles_stay_on_drivable_area(worlds) -> None:
    for w in worlds:
        assert not (p := inv.off_road_problems(w)), p[:3]


def test_kinematics_are_bounded(worlds) -> None:
    for w in worlds:
        assert not (p := inv.kinematic_problems(w)), p[:3]


def test_ego_is_a_moving_vehicle_valid_throughout(worlds) -> None:
    for w in worlds:
        assert not (p := inv.ego_problems(w)), p[:3]


def test_vehicles_enter_and_leave_only_at_the_world_edge(worlds) -> None:
    for w in worlds:
        assert not (p := inv.edge_problems(w)), p[:3]


def test_labels_are_annotations_of_the_true_tracks(worlds) -> None:
    assert [p for w in worlds for p in inv.label_problems(w)] == []


def test_regression_seeds_keep_their_layout_and_are_deterministic() -> None:
    cfg = WorldConfig.preset("demo")
    # The lone-road seeds must still be lone roads (fixed, not swapped for another layout).
    for seed in (77, 91):
        a, b = build_world(seed, cfg), build_world(seed, cfg)
        assert a.network.layout == "road"
        assert a.tracks.positions.tobytes() == b.tracks.positions.tobytes()
        assert a.tracks.valid.tobytes() == b.tracks.valid.tobytes()


@pytest.mark.parametrize("preset", ["demo", "tiny"])
def test_lone_roads_start_and_end_beyond_the_world(preset: str) -> None:
    cfg = WorldConfig.preset(preset)
    road_half = cfg.max_road_half_width_m
    for k in range(60):
        plan = roads._plan("road", np.random.default_rng(k), cfg, road_half)
        xy = plan.arms[0].xy
        for end in (xy[0], xy[-1]):
            assert np.abs(end).max() > cfg.world_half_m + 20, f"rng {k}: the road ends at {end}, in the world"
        assert np.abs(xy).max(axis=1).min() < cfg.world_half_m, f"rng {k}: the road never enters the world"
        # Unit steps: no jump where the road was extended back.
        step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        assert step.max() < roads.STEP_M * 1.01


def test_route_stuck_before_a_closed_turn_is_refused_not_raised() -> None:
    """Seed 39: a 42 m link lane whose only turn is closed and too short for a comfortable lane
    change; the walk now makes a tight change or gives up (None), never calls choice on nothing."""
    from bevtraj.sim import world
    from bevtraj.sim.parameters import ROUTE_STEP
    from bevtraj.sim.raster import build_raster
    from bevtraj.sim.scenery import build_scenery
    from bevtraj.sim.traffic.routes import build_route

    cfg = WorldConfig.preset("demo")
    net = roads.build_network(world._rng(39, 1), cfg)
    scenery = build_scenery(net, build_raster(net, cfg), cfg, world._rng(39, 2), True)
    closures = {c.lane: c for c in scenery.closures}
    assert closures, "seed 39 is expected to close a lane"
    closed = set(closures)
    # Arm lanes whose own turns all lead into a closed lane.
    blocked = [
        ln
        for ln in net.lanes
        if ln.kind == "arm"
        and ln.successors
        and all(net.lanes[c].successors[0] in closed for c in ln.successors)
    ]
    assert blocked
    rng = np.random.default_rng(0)
    built = 0
    for ln in blocked:
        for s0 in np.linspace(0, ln.length - 1, 12):
            route = build_route(net, closures, rng, ln, float(s0))
            if route is None:
                continue
            built += 1
            # It drives on: past this lane's end, through a junction, with a lane change.
            assert route.length > ln.length - s0 + 5
            assert route.junctions and route.maneuvers
            assert np.abs(np.diff(route.xy, axis=0)).max() < ROUTE_STEP * 1.5
    assert built > 0


def _ring_runs(w) -> list[tuple[float, float]]:
    """Per moving vehicle that drives on the ring: (heading change, mean sign of its angular motion
    about the centre) over its steps with the centre within 1 m of the ring lane circle."""
    tr, jn = w.tracks, w.network.junctions[0]
    out = []
    for a in np.flatnonzero((tr.types != 1) & ~tr.parked):  # vehicles and cyclists
        steps = np.flatnonzero(tr.valid[a])
        rel = tr.positions[a, steps] - jn.center
        on = np.abs(np.hypot(rel[:, 0], rel[:, 1]) - jn.ring_radius) < 1.0
        if on.sum() < 5:
            continue
        heading = np.unwrap(tr.headings[a, steps])[on]
        around = np.diff(np.unwrap(np.arctan2(rel[on, 1], rel[on, 0])))
        moving = np.abs(around) > 1e-4
        out.append((float(heading.max() - heading.min()), float(np.sign(around[moving]).mean())))
    return out


def test_roundabout_worlds_are_roundabouts(roundabouts) -> None:
    for w in roundabouts:
        assert w.network.layout == "roundabout"
        (jn,) = w.network.junctions
        assert 12.0 <= jn.ring_radius <= 25.0 and 3 <= len(w.network.arms) <= 4
        # The island is no drivable ground; the ring lane circle is.
        ring = jn.center + jn.ring_radius * np.stack(
            (np.cos(np.arange(0, 6.28, 0.1)), np.sin(np.arange(0, 6.28, 0.1))), 1
        )
        assert w.raster.drivable_at(ring).all()
        assert not w.raster.drivable_at(jn.center[None] + np.array([[0.0, 0.0], [2.0, -3.0]])).any()


def test_vehicles_traverse_the_ring(roundabouts) -> None:
    turns = [turn for w in roundabouts for turn, _sign in _ring_runs(w)]
    assert len(turns) >= 2 * len(roundabouts), "too few vehicles drive on the rings"
    assert max(turns) > np.pi / 2, f"no vehicle turns by more than 90 degrees on a ring: {max(turns):.2f} rad"


def test_ring_traffic_is_one_way_counter_clockwise(roundabouts) -> None:
    for w in roundabouts:
        signs = [sign for _turn, sign in _ring_runs(w)]
        assert signs, f"seed {w.seed}: nobody on the ring"
        assert min(signs) > 0.9, f"seed {w.seed}: ring traffic not all counter-clockwise: {signs}"


def test_roundabout_share_of_default_layouts() -> None:
    cfg = WorldConfig.preset("demo")
    layouts = [roads._draw_layout(np.random.default_rng(k), cfg) for k in range(600)]
    share = layouts.count("roundabout") / len(layouts)
    assert 0.05 < share < 0.12, share
    # Lone roads and linked junctions are never replaced, so their seeds keep their roads.
    plain = cfg.with_updates(layouts=("road", "t_junction", "cross", "double"))
    for k in range(200):
        new = roads._draw_layout(np.random.default_rng(k), cfg)
        old = roads._draw_layout(np.random.default_rng(k), plain)
        assert new == old or (new == "roundabout" and old in ("t_junction", "cross"))
