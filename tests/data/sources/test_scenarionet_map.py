"""ScenarioNet map_features -> scene maps: types, the stored or inferred lane graph, real data."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from bevtraj.data.dataset import WindowDataset
from bevtraj.data.map_crop import VectorMapConfig
from bevtraj.data.schema import DataError
from bevtraj.data.sources.base import make_source
from bevtraj.data.sources.scenarionet_map import map_type, parse_map_features
from bevtraj.data.vector_map import MapType


def test_types() -> None:
    assert map_type("LANE_SURFACE_STREET") == MapType.LANE
    assert map_type("LANE_FREEWAY") == MapType.LANE
    assert map_type("LANE_BIKE_LANE") == MapType.BIKE_LANE
    assert map_type("ROAD_LINE_BROKEN_SINGLE_WHITE") == MapType.LINE_BROKEN
    assert map_type("ROAD_LINE_SOLID_DOUBLE_YELLOW") == MapType.LINE_SOLID
    assert map_type("ROAD_EDGE_BOUNDARY") == MapType.ROAD_EDGE
    assert map_type("CROSSWALK") == MapType.CROSSWALK
    assert map_type("STOP_SIGN") == MapType.OTHER


def lane(x0: float, x1: float) -> np.ndarray:
    return np.array([[x0, 0.0, 0.0], [x1, 0.0, 0.0]])


def test_stored_exit_lanes_are_the_graph_and_bad_entries_are_counted() -> None:
    features = {
        "a": {"type": "LANE_SURFACE_STREET", "polyline": lane(0, 10), "exit_lanes": ["b", "gone", "a"]},
        "b": {"type": "LANE_SURFACE_STREET", "polyline": lane(10, 20), "exit_lanes": []},
        "n": {"type": "LANE_SURFACE_STREET", "polyline": np.array([[0.0, np.nan], [1.0, 1.0]])},
        "s": {"type": "STOP_SIGN", "position": [1.0, 2.0]},  # no polyline: left out
        "w": {"type": "CROSSWALK", "polygon": [[0, 0], [4, 0], [4, 3], [0, 3]], "polyline": [[0, 0], [4, 0]]},
    }
    with pytest.warns(UserWarning) as caught:
        m = parse_map_features(features, "sd_x.pkl")
    text = str(caught[0].message)
    assert "1 polylines with NaN/inf" in text and "1 dangling" in text and "1 cyclic" in text
    assert m.types.tolist() == [int(MapType.LANE), int(MapType.LANE), int(MapType.CROSSWALK)]
    assert m.successors == ((1,), (), ())
    assert len(m.polylines[2]) == 4  # the crosswalk's polygon, not its polyline
    with pytest.raises(DataError, match="not a dict"):
        parse_map_features([1, 2], "sd_x.pkl")


def test_without_exit_lanes_the_graph_is_inferred() -> None:
    features = {
        "a": {"type": "LANE_SURFACE_STREET", "polyline": lane(0, 10)},
        "b": {"type": "LANE_SURFACE_STREET", "polyline": lane(10, 20)},
    }
    assert parse_map_features(features, "x").successors == ((1,), ())


def test_real_mini_val_crops(scenarionet_root: Path) -> None:
    source = make_source("scenarionet", scenarionet_root, min_moving_distance=6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = WindowDataset(source, "mini_val", sensors=False, vector_map=VectorMapConfig())
    s = ds[0]
    assert s.map_mask is not None and s.map_types is not None and s.map_successors is not None
    lanes = s.map_mask & (s.map_types == int(MapType.LANE))
    assert lanes.sum() > 10 and (s.map_mask & (s.map_types == int(MapType.LINE_SOLID))).any()
    assert (s.map_successors[lanes] >= 0).any()
    # A moving target drives on a lane: some centreline passes within 2 m of it.
    assert s.map_polylines is not None and s.map_points_valid is not None
    d = np.linalg.norm(s.map_polylines[lanes], axis=-1)[s.map_points_valid[lanes]]
    assert d.min() < 2.0
