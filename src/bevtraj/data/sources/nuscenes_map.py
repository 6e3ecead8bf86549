"""nuScenes map expansion -> :class:`~bevtraj.data.vector_map.SceneMap` (world frame).

Needs the devkit's map expansion (``maps/expansion/<location>.json`` under the data root, a
separate download from nuScenes). Lane and lane-connector centrelines come from
``NuScenesMap.discretize_lanes`` (``LANE_SPACING_M``), their successors from
``get_outgoing_lane_ids``; lane dividers become LINE_BROKEN and road dividers LINE_SOLID.
Without the expansion a :class:`DataError` says what to download and where (windows of that scene
are then skipped by a dataset that asked for a map).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from bevtraj.data.schema import DataError
from bevtraj.data.vector_map import MapType, SceneMap, build_scene_map

LANE_SPACING_M = 1.0
"""Resolution of the discretised lane centrelines (metres)."""
EXPANSION = Path("maps") / "expansion"

_MAPS: dict[tuple[str, str], SceneMap] = {}


def expansion_file(root: Path, location: str) -> Path:
    return Path(root) / EXPANSION / f"{location}.json"


def nuscenes_scene_map(root: Path, location: str) -> SceneMap:
    """The vector map of one nuScenes location (read once per process and location).

    Raises:
        DataError: The map expansion file is missing or the devkit cannot read it.
    """
    key = (str(root), location)
    if key not in _MAPS:
        path = expansion_file(root, location)
        if not path.is_file():
            raise DataError(
                f"{path}: nuScenes map expansion not found; vector maps of nuScenes need the devkit's "
                f"map expansion (nuScenes-map-expansion-v1.3.zip from nuscenes.org, unpacked into "
                f"{Path(root) / 'maps'})"
            )
        try:
            from nuscenes.map_expansion.map_api import NuScenesMap

            nusc_map = NuScenesMap(dataroot=str(root), map_name=location)
        except ImportError:
            raise DataError(
                "nuScenes vector maps need nuscenes-devkit: pip install bevtraj[nuscenes]"
            ) from None
        except Exception as err:  # the devkit asserts / raises anything on a bad file
            raise DataError(
                f"{path}: the devkit could not read the map ({type(err).__name__}: {err})"
            ) from None
        _MAPS[key] = map_from_devkit(nusc_map, str(path))
    return _MAPS[key]


def map_from_devkit(nusc_map: Any, where: str) -> SceneMap:
    """Convert a ``NuScenesMap`` (or anything with its lane / divider API) into a scene map."""
    tokens = [r["token"] for r in nusc_map.lane] + [r["token"] for r in nusc_map.lane_connector]
    poses = nusc_map.discretize_lanes(tokens, LANE_SPACING_M)
    index = {tok: i for i, tok in enumerate(tokens)}
    lines: list[Any] = [
        np.asarray(poses.get(tok, []), dtype=np.float64).reshape(-1, 3)[:, :2] for tok in tokens
    ]
    types = [int(MapType.LANE)] * len(tokens)
    successors = [[index.get(t, -1) for t in nusc_map.get_outgoing_lane_ids(tok)] for tok in tokens]
    for layer, kind in (("lane_divider", MapType.LINE_BROKEN), ("road_divider", MapType.LINE_SOLID)):
        for record in getattr(nusc_map, layer, []):
            line = nusc_map.extract_line(record["line_token"])
            lines.append(
                np.asarray(line.coords, dtype=np.float64).reshape(-1, 2)
                if not line.is_empty
                else np.zeros((0, 2))
            )
            types.append(int(kind))
            successors.append([])
    return build_scene_map(lines, types, successors, where)
