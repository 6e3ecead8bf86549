"""The world's population (issue 13): rows of parked vehicles and two-wheelers, cones and barriers
as static agents of type OTHER, crowds of pedestrians; all static agents stay clear of the lanes,
never move, are no prediction targets, and sensors see cones and barriers with their own material."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import sim_invariants as inv

from bevtraj.conventions import AgentType
from bevtraj.data.sources.sim.scene import world_scene
from bevtraj.data.sources.sim.source import select_windows
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.raster import Material
from bevtraj.sim.traffic.pedestrians import crowd
from bevtraj.sim.validate import traffic_problems
from bevtraj.sim.world import World, build_world

SEEDS = range(4)


def _config() -> WorldConfig:
    tiny = WorldConfig.preset("tiny")
    return tiny.with_updates(p_construction=1.0, num_roadworks=(2, 4), parking_occupancy=(0.8, 1.0))


@pytest.fixture(scope="module")
def populated() -> list[World]:
    return [build_world(seed, _config()) for seed in SEEDS]


def _statics(w: World) -> np.ndarray:
    st = w.scenery.statics
    return np.arange(len(w.tracks.types) - len(st), len(w.tracks.types))


def test_static_agents_never_move_and_are_valid_all_scene(populated) -> None:
    for w in populated:
        tr, rows = w.tracks, _statics(w)
        assert len(rows) > 20, f"seed {w.seed}: only {len(rows)} static agents"
        assert tr.valid[rows].all() and tr.parked[rows].all()
        assert np.ptp(tr.positions[rows], axis=1).max() == 0.0
        kinds = set(tr.types[rows].tolist())
        assert {int(AgentType.VEHICLE), int(AgentType.OTHER)} <= kinds, kinds


def test_parked_rows_stand_clear_of_every_lane(populated) -> None:
    """Every corner of a parked vehicle or two-wheeler is farther than half a lane width from every
    lane centreline sample (it stands in the parking strip, not in a lane)."""
    for w in populated:
        tr, net = w.tracks, w.network
        rows = [r for r in _statics(w) if tr.types[r] != AgentType.OTHER]
        c = inv.corners(tr.positions[rows, 0], tr.headings[rows, 0], tr.sizes[rows], 0.0).reshape(-1, 2)
        lanes = np.concatenate([ln.xy for ln in net.lanes])
        d = np.sqrt(((c[:, None] - lanes[None]) ** 2).sum(-1)).min(axis=1)
        assert d.min() > net.lane_width / 2, f"seed {w.seed}: a parked corner {d.min():.2f} m from a lane"


def test_rows_line_the_curbs(populated) -> None:
    """Rows: most parked vehicles have a neighbour on the same curb within two slots."""
    for w in populated:
        tr = w.tracks
        rows = [r for r in _statics(w) if tr.types[r] == AgentType.VEHICLE]
        xy = tr.positions[rows, 0]
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert (d.min(axis=1) < 13.0).mean() > 0.7


def test_no_boxes_overlap_static_agents_included(populated) -> None:
    for w in populated:
        assert inv.overlap_problems(w) == []
        assert inv.off_road_problems(w) == []
        assert inv.kinematic_problems(w) == []


def test_validator_finds_overlaps_with_static_agents(populated) -> None:
    w = populated[0]
    others = [r for r in _statics(w) if w.tracks.types[r] == AgentType.OTHER]
    tr = copy.deepcopy(w.tracks)
    tr.positions[others[1]] = tr.positions[others[0]]  # one cone onto another
    assert any("overlap at step 0" in p for p in traffic_problems(tr, w.raster, w.config))
    tr = copy.deepcopy(w.tracks)
    tr.positions[others[0]] = tr.positions[tr.ego, 40]  # a cone onto the ego at step 40
    hits = [p for p in traffic_problems(tr, w.raster, w.config) if "overlap" in p]
    pair = sorted((int(tr.ego), int(others[0])))
    assert any(p.startswith(f"agents {pair[0]} and {pair[1]} overlap") for p in hits), hits
    steps = [int(p.rsplit(" ", 1)[1]) for p in hits]
    assert min(steps) <= 40 <= max(steps) + 40  # found around the step it was put there


def test_static_agents_are_never_targets(populated) -> None:
    for w in populated[:2]:
        scene = world_scene(w, "pop", sensors=False)
        static = set(_statics(w).tolist())
        for win in select_windows(scene, w.config):
            assert win.target_index not in static
        assert sum(i.startswith("o") for i in scene.agent_ids) == int(
            (w.tracks.types == AgentType.OTHER).sum()
        )


def test_sensors_see_cones_and_barriers_in_their_own_material(populated) -> None:
    w = populated[0]
    boxes = w.boxes_at(w.config.sensor_start)
    st = w.scenery.statics
    rows = _statics(w)
    mat = {int(r): int(m) for r, m in zip(boxes.instance, boxes.material, strict=True) if r >= 0}
    for r, kind, m in zip(rows, st.kind, st.material, strict=True):
        if kind == AgentType.OTHER:
            assert mat[int(r)] == m and m in (Material.CONE, Material.BARRIER)
    assert any(w.agent_materials[r] == Material.CONE for r in rows)


def test_crowded_scenes_have_many_more_pedestrians(populated) -> None:
    w = populated[0]
    drive = w.tracks.positions[w.tracks.ego, ::5]
    quiet = [
        crowd(w.network, w.config.with_updates(p_crowded=0.0), np.random.default_rng(s), drive)
        for s in range(6)
    ]
    busy = [
        crowd(w.network, w.config.with_updates(p_crowded=1.0), np.random.default_rng(s), drive)
        for s in range(6)
    ]

    def size(c) -> int:
        return len(c.walks) + len(c.standing)

    assert np.mean([size(c) for c in busy]) > 8 * np.mean([size(c) for c in quiet])
    assert any(len(c.standing) for c in busy) and any(len(c.walks) for c in busy)
    none = crowd(w.network, w.config.with_updates(crowd_median=0.0), np.random.default_rng(0), drive)
    assert size(none) == 0


def test_crowd_stands_and_walks_on_the_sidewalks() -> None:
    """With no regular pedestrians (who cross at crosswalks), every pedestrian is of the crowd:
    none ever sets foot on drivable ground, and some of them stand still all scene."""
    cfg = _config().with_updates(num_pedestrians=(0, 0), crowd_median=20.0, layouts=("cross", "roundabout"))
    standing = 0
    for seed in range(3):
        w = build_world(seed, cfg)
        tr = w.tracks
        peds = np.flatnonzero(tr.types == AgentType.PEDESTRIAN)
        assert len(peds) > 0
        for a in peds:
            xy = tr.positions[a, tr.valid[a]]
            inside = np.abs(xy).max(axis=1) < w.raster.half - 1
            assert not w.raster.drivable_at(xy[inside][:, None]).any(), f"seed {w.seed} pedestrian {a}"
            standing += int(tr.valid[a].all() and np.ptp(xy, axis=0).max() == 0.0)
    assert standing > 0


def test_population_is_deterministic() -> None:
    a, b = build_world(2, _config()), build_world(2, _config())
    assert a.tracks.positions.tobytes() == b.tracks.positions.tobytes()
    assert a.tracks.types.tobytes() == b.tracks.types.tobytes()


def test_a_crowd_walk_at_once_matches_the_step_by_step_walker() -> None:
    from bevtraj.geometry import arc_length
    from bevtraj.sim.traffic.pedestrians import Pedestrian, step_pedestrians, walk_path
    from bevtraj.sim.traffic.recorder import TrackRecorder

    # An L-shaped sidewalk walk, ended before the scene is (the walker then leaves the scene).
    path = np.concatenate(
        [np.c_[np.arange(0, 10, 0.25), np.zeros(40)], np.c_[np.full(40, 10.0), np.arange(0, 10, 0.25)]]
    )
    s_path = arc_length(path)
    steps, speed = 200, 1.3
    loop = TrackRecorder(steps)
    ped = Pedestrian(loop.new_row(int(AgentType.PEDESTRIAN), (0.6, 0.6, 1.7)), path, s_path, speed, 0.0, None)
    for t in range(steps):
        step_pedestrians([ped], [], t, np.zeros(0, dtype=bool), loop)
    xy, heading = walk_path(path, s_path, speed, steps)
    n = int(loop.valid[0].sum())
    assert loop.valid[0][:n].all() and 100 < n < steps  # valid from the start until it walks off
    assert len(xy) == n
    np.testing.assert_allclose(xy, loop.positions[0][:n], atol=1e-9)
    np.testing.assert_allclose(heading, loop.headings[0][:n], atol=1e-12)
