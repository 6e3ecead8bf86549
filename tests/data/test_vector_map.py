"""Scene maps: cleaning of bad input (counted), the geometric lane graph, lazy building."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from bevtraj.data.schema import DataError
from bevtraj.data.vector_map import (
    LazySceneMap,
    MapType,
    SceneMap,
    build_scene_map,
    infer_successors,
    lanes_map,
)

LANE, LINE = int(MapType.LANE), int(MapType.LINE_SOLID)


def straight(x0: float, x1: float, y: float = 0.0, n: int = 5) -> np.ndarray:
    return np.stack((np.linspace(x0, x1, n), np.full(n, y)), axis=1)


def test_bad_polylines_and_successors_are_dropped_and_counted() -> None:
    lines = [
        straight(0, 10),  # 0 ok
        np.array([[10.0, 0.0], [np.nan, 1.0], [20.0, 0.0]]),  # 1 NaN -> dropped
        np.array([[5.0, 5.0]]),  # 2 single point -> dropped
        np.array([[7.0, 7.0], [7.0, 7.0]]),  # 3 two equal points -> dropped
        straight(10, 20),  # 4 ok -> new index 1
        straight(0, 10, y=2.0),  # 5 a painted line -> new index 2
        "not a polyline",  # 6 malformed -> dropped
    ]
    types = [LANE, LANE, LANE, LANE, LANE, LINE, LANE]
    successors = [[4, 1, 99, 5, 0], [], [], [], [4], [], []]  # ok, dropped, out of range, to a line, self
    with pytest.warns(UserWarning) as caught:
        m = build_scene_map(lines, types, successors, "test.pkl")
    text = str(caught[0].message)
    assert "test.pkl" in text
    assert "1 polylines with NaN/inf points dropped" in text
    assert "2 polylines with fewer than 2 distinct points dropped" in text
    assert "1 malformed polylines dropped" in text
    assert "3 dangling successors dropped" in text
    assert "2 cyclic successors (self-loops) dropped" in text
    assert m.num_polylines == 3
    assert m.types.tolist() == [LANE, LANE, LINE]
    assert m.successors == ((1,), (), ())


def test_clean_input_gives_no_warning_and_scene_map_checks_itself(recwarn: pytest.WarningsRecorder) -> None:
    m = build_scene_map([straight(0, 10), straight(10, 20)], [LANE, LANE], [[1], []], "x")
    assert m.successors == ((1,), ()) and not recwarn.list
    with pytest.raises(DataError, match="successors"):
        SceneMap((straight(0, 1),), np.array([LANE]), ((0,),))
    with pytest.raises(DataError, match="polyline 0"):
        SceneMap((np.zeros((1, 2)),), np.array([LANE]), ((),))
    with pytest.raises(DataError, match="2 polylines"):
        SceneMap((straight(0, 1), straight(1, 2)), np.array([LANE]), ((), ()))
    with pytest.raises(DataError, match="types"):
        build_scene_map([straight(0, 1)], [], None, "x")


def test_an_empty_map_is_valid() -> None:
    m = build_scene_map([], [], None, "x")
    assert m.num_polylines == 0 and m.types.shape == (0,)


def test_inferred_successors_follow_end_to_start_and_direction() -> None:
    lines = [
        straight(0, 10),  # 0 -> 1 (straight on) and 2 (turn)
        straight(10, 20),  # 1
        np.array([[10.0, 0.1], [12.0, 2.0], [12.0, 10.0]]),  # 2 starts 0.1 m from 0's end
        straight(10, 0, y=0.0),  # 3 starts at 0's end but runs backwards (and 0 is a U-turn from it)
        straight(10.0, 20.0, y=1.0),  # 4 starts 1 m away: too far
        straight(10, 20, y=0.0),  # 5 a painted line, not a lane
    ]
    types = np.array([LANE, LANE, LANE, LANE, LANE, LINE])
    assert infer_successors(lines, types) == [(1, 2), (), (), (), (), ()]
    assert infer_successors(lines, types, tolerance_m=1.5)[0] == (1, 2, 4)


def test_lazy_map_builds_once_and_pickles_without_the_map() -> None:
    lazy = LazySceneMap(lanes_map, (straight(0, 10), straight(10, 20)), "lazy")
    first = lazy.get()
    assert lazy.get() is first and first.successors == ((1,), ())
    clone = pickle.loads(pickle.dumps(lazy))
    assert clone._map is None and clone.get().successors == ((1,), ())
