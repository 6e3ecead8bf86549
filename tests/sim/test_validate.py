"""The traffic validator finds each kind of broken invariant, and build_world redraws bad traffic
deterministically."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from bevtraj.conventions import AgentType
from bevtraj.sim import world as world_mod
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.validate import traffic_problems
from bevtraj.sim.world import World, build_world


@pytest.fixture(scope="module")
def small() -> World:
    return build_world(5, WorldConfig.preset("tiny"))


def _moving_full(w: World) -> int:
    tr = w.tracks
    ok = np.isin(tr.types, [AgentType.VEHICLE]) & ~tr.parked & tr.valid.all(axis=1)
    ok[tr.ego] = False
    rows = np.flatnonzero(ok)
    assert len(rows), "the test world needs a moving vehicle valid throughout besides the ego"
    return int(rows[0])


def test_valid_world_has_no_problems(small) -> None:
    assert traffic_problems(small.tracks, small.raster, small.config) == []


def test_overlap_is_found(small) -> None:
    tr = copy.deepcopy(small.tracks)
    a, t = _moving_full(small), 30
    tr.positions[a, t] = tr.positions[tr.ego, t] + 0.5  # half a metre from the ego's centre
    tr.headings[a, t] = tr.headings[tr.ego, t]
    probs = traffic_problems(tr, small.raster, small.config)
    assert any(f"overlap at step {t}" in p and str(a) in p for p in probs), probs


def test_acceleration_spike_and_heading_error_are_found(small) -> None:
    tr = copy.deepcopy(small.tracks)
    a = _moving_full(small)
    step = tr.positions[a, 21] - tr.positions[a, 20]
    tr.positions[a, 21:] += step  # one step twice as long: a speed jump
    probs = traffic_problems(tr, small.raster, small.config)
    assert any(p.startswith(f"agent {a}: |acceleration|") for p in probs), probs
    tr = copy.deepcopy(small.tracks)
    tr.headings[a, 40:] += 0.5  # turned sideways to its motion
    probs = traffic_problems(tr, small.raster, small.config)
    assert any(p.startswith(f"agent {a}: heading") for p in probs), probs
    assert any(p.startswith(f"agent {a}: yaw rate") for p in probs), probs


def test_vanishing_mid_map_and_off_road_are_found(small) -> None:
    tr = copy.deepcopy(small.tracks)
    a = _moving_full(small)
    tr.valid[a, 50:] = False
    probs = traffic_problems(tr, small.raster, small.config)
    assert any(p.startswith(f"agent {a}: appears or vanishes at step 49") for p in probs), probs
    tr = copy.deepcopy(small.tracks)
    tr.positions[a] += 25.0 * np.array([-np.sin(tr.headings[a]), np.cos(tr.headings[a])]).T  # 25 m aside
    probs = traffic_problems(tr, small.raster, small.config)
    assert any(p.startswith(f"agent {a}: off the drivable area") for p in probs), probs


def test_bad_traffic_is_redrawn_deterministically(monkeypatch) -> None:
    cfg = WorldConfig.preset("tiny")
    plain = build_world(5, cfg)
    calls: list[int] = []

    def reject_first(tracks: object, raster: object, config: object) -> list[str]:
        calls.append(1)
        return ["rejected"] if len(calls) % 2 == 1 else []

    monkeypatch.setattr(world_mod, "traffic_problems", reject_first)
    a = build_world(5, cfg)
    b = build_world(5, cfg)
    assert len(calls) == 4  # two draws per build
    assert a.tracks.positions.tobytes() == b.tracks.positions.tobytes()
    assert a.tracks.positions.shape != plain.tracks.positions.shape or not np.array_equal(
        a.tracks.positions, plain.tracks.positions
    )
    assert a.network.layout == plain.network.layout  # the same roads, only the traffic redrawn


def test_layout_without_valid_traffic_is_redrawn_from_a_sub_seed(monkeypatch) -> None:
    cfg = WorldConfig.preset("tiny")
    plain = build_world(5, cfg)
    real = world_mod.simulate
    calls: list[int] = []

    def fail_first_layout(net: Any, scenery: Any, config: Any, rng: Any) -> Any:
        calls.append(1)
        if len(calls) <= world_mod.TRAFFIC_TRIES:
            raise RuntimeError("sim: could not place the ego")
        return real(net, scenery, config, rng)

    monkeypatch.setattr(world_mod, "simulate", fail_first_layout)
    a = build_world(5, cfg)
    calls.clear()
    b = build_world(5, cfg)
    assert len(calls) == world_mod.TRAFFIC_TRIES + 1
    assert not np.array_equal(a.network.lanes[0].xy, plain.network.lanes[0].xy)  # new roads
    assert a.network.lanes[0].xy.tobytes() == b.network.lanes[0].xy.tobytes()
    assert a.tracks.positions.tobytes() == b.tracks.positions.tobytes()
    assert a.conditions == plain.conditions  # weather and light stay those of the seed
