"""ScenarioNet ``map_features`` -> :class:`~bevtraj.data.vector_map.SceneMap` (world frame).

A scenario's ``map_features`` is a dict: feature id -> {``type``, ``polyline`` (L, 2 or 3) and/or
``polygon`` (L, 2 or 3), for lanes optionally ``entry_lanes`` / ``exit_lanes`` (feature ids)}.
Types (MetaDrive's names): ``LANE_BIKE_LANE`` -> BIKE_LANE, other ``LANE_*`` -> LANE,
``ROAD_LINE_BROKEN_*`` -> LINE_BROKEN, other ``ROAD_LINE_*`` -> LINE_SOLID, ``ROAD_EDGE_*`` and
``BOUNDARY_*`` -> ROAD_EDGE, ``CROSSWALK`` -> CROSSWALK (its polygon), everything else -> OTHER.
Features with neither a polyline nor a polygon (stop-sign points) are left out. The lane graph is
the lanes' ``exit_lanes`` when the converter stored them; the nuScenes converter does not, so it
is then inferred from geometry (lane ends meet successor starts exactly in nuScenes).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bevtraj.data.schema import DataError
from bevtraj.data.vector_map import MapType, SceneMap, build_scene_map


def map_type(name: str) -> MapType:
    """ScenarioNet / MetaDrive map feature type name -> :class:`MapType`."""
    name = name.upper()
    if name.startswith("LANE_BIKE"):
        return MapType.BIKE_LANE
    if name.startswith("LANE"):
        return MapType.LANE
    if name.startswith("ROAD_LINE_BROKEN"):
        return MapType.LINE_BROKEN
    if name.startswith("ROAD_LINE"):
        return MapType.LINE_SOLID
    if name.startswith(("ROAD_EDGE", "BOUNDARY")):
        return MapType.ROAD_EDGE
    if name == "CROSSWALK":
        return MapType.CROSSWALK
    return MapType.OTHER


def parse_map_features(features: Any, where: str) -> SceneMap:
    """Build the scene map of one scenario's ``map_features`` (repairs counted in one warning).

    Args:
        features: The ``map_features`` dict.
        where: The scenario file, for messages.

    Raises:
        DataError: ``features`` is not a dict of feature dicts.
    """
    if not isinstance(features, dict):
        raise DataError(f"{where}: map_features is not a dict")
    ids: list[str] = []
    lines: list[Any] = []
    types: list[int] = []
    exits: list[Any] = []
    for fid, feature in features.items():
        if not isinstance(feature, dict):
            raise DataError(f"{where}: map feature {fid!r} is not a dict")
        kind = map_type(str(feature.get("type", "")))
        key = "polygon" if kind == MapType.CROSSWALK and "polygon" in feature else "polyline"
        points = feature.get(key, feature.get("polygon"))
        if points is None:
            continue
        ids.append(str(fid))
        lines.append(points)
        types.append(int(kind))
        exits.append(feature.get("exit_lanes"))
    successors = None
    if any(e is not None for e in exits):
        index = {fid: i for i, fid in enumerate(ids)}
        successors = [
            [index.get(str(j), -1) for j in (e if isinstance(e, list | tuple | np.ndarray) else [])]
            for e in exits
        ]
    return build_scene_map(lines, types, successors, where)
