"""nuScenes vector maps: a clear error without the map expansion; the devkit API converted."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bevtraj.data.dataset import WindowDataset
from bevtraj.data.map_crop import VectorMapConfig
from bevtraj.data.schema import DataError
from bevtraj.data.sources.nuscenes_map import map_from_devkit, nuscenes_scene_map
from bevtraj.data.vector_map import LazySceneMap, MapType

sys.path.insert(0, str(Path(__file__).parent))


def test_missing_expansion_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match=r"map expansion not found.*nuScenes-map-expansion"):
        nuscenes_scene_map(tmp_path, "boston-seaport")


def test_scenes_without_the_expansion_are_skipped_with_the_reason(
    real_data: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:
    pytest.importorskip("nuscenes")
    import nuscenes_tables as tables

    from bevtraj.data.sources.nuscenes import NuScenesSource

    root = tmp_path_factory.mktemp("nuscenes_map")
    tables.build(real_data, root)
    source = NuScenesSource(root, version=tables.VERSION, sweeps=0, cameras=False)
    scene = source.load_scene(tables.SCENE)
    assert isinstance(scene.vector_map, LazySceneMap)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(DataError, match="map expansion not found"):
            WindowDataset(source, "mini_train", sensors=False, vector_map=VectorMapConfig())


class _Line:
    def __init__(self, coords: list[tuple[float, float]]) -> None:
        self.coords, self.is_empty = coords, not coords


class StubMap:
    """The part of ``NuScenesMap``'s API the converter uses."""

    def __init__(self) -> None:
        self.lane = [{"token": "a"}, {"token": "b"}]
        self.lane_connector = [{"token": "c"}]
        self.lane_divider = [{"line_token": "l1"}, {"line_token": "l2"}]
        self.road_divider = [{"line_token": "l3"}]

    def discretize_lanes(self, tokens: list[str], resolution: float) -> dict[str, Any]:
        assert resolution == 1.0
        return {
            "a": [(0.0, 0.0, 0.0), (5.0, 0.0, 0.0)],
            "b": [(5.0, 0.0, 0.0), (10.0, 0.0, 0.0)],
            "c": [(5.0, 0.0, 0.0)],  # a single pose: dropped
        }

    def get_outgoing_lane_ids(self, token: str) -> list[str]:
        return {"a": ["b", "c", "zz"], "b": ["b"], "c": []}[token]

    def extract_line(self, token: str) -> _Line:
        return {
            "l1": _Line([(0.0, 2.0), (10.0, 2.0)]),
            "l2": _Line([]),
            "l3": _Line([(0.0, -2.0), (9.0, -2.0)]),
        }[token]


def test_devkit_api_is_converted_and_bad_parts_counted() -> None:
    with pytest.warns(UserWarning) as caught:
        m = map_from_devkit(StubMap(), "stub.json")
    text = str(caught[0].message)
    assert "2 polylines with fewer than 2 distinct points" in text  # lane c, divider l2
    assert "2 dangling successors" in text and "1 cyclic" in text  # a -> c, a -> zz; b -> b
    assert m.types.tolist() == [int(MapType.LANE)] * 2 + [int(MapType.LINE_BROKEN), int(MapType.LINE_SOLID)]
    assert m.successors == ((1,), (), (), ())
    assert np.allclose(m.polylines[0], [[0, 0], [5, 0]])
