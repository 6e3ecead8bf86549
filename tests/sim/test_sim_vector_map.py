"""The embedded world's vector map: its ground-truth lanes, lane graph inferred exactly."""

from __future__ import annotations

import numpy as np

from bevtraj.data.vector_map import MapType, infer_successors, lanes_map
from bevtraj.sim.config import WorldConfig
from bevtraj.sim.roads import build_network


def test_inferred_lane_graph_is_the_ground_truth_graph() -> None:
    cfg = WorldConfig.preset("tiny").with_updates(
        layouts=("road", "t_junction", "cross", "double", "roundabout")
    )
    checked = 0
    for seed in range(12):
        try:
            net = build_network(np.random.default_rng(seed), cfg)
        except RuntimeError:
            continue
        # As the scene cache stores them (float32), then as the sim's Scene carries them.
        lines = [ln.xy.astype(np.float32).astype(np.float64) for ln in net.lanes]
        truth = [tuple(sorted(ln.successors)) for ln in net.lanes]
        assert infer_successors(lines, np.zeros(len(lines), dtype=np.int64)) == truth
        m = lanes_map(lines, "sim")
        assert m.successors == tuple(truth) and (m.types == int(MapType.LANE)).all()
        checked += 1
    assert checked >= 8
