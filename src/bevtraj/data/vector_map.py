"""Vector maps of a scene (world frame): polylines with types and the lane graph (successors).

HD-map baselines only: BEVTraj itself never reads a map. A :class:`SceneMap` holds M polylines
(lane centrelines, painted lines, road edges, crosswalk outlines), their :class:`MapType` and, for
centrelines, the indices of the lanes that continue them. Sources build it with
:func:`build_scene_map`, which repairs bad input and counts it in one warning: polylines with NaN /
inf points or fewer than two distinct points are dropped, successors that point nowhere (out of
range, to a dropped polyline, to a non-centreline) are dropped as dangling, self-loops are dropped
as cyclic. Longer cycles (a roundabout ring) are legitimate and kept; route search must bound them
(:mod:`bevtraj.baselines.lane_following` does).

Sources without a stored lane graph get it from geometry (:func:`infer_successors`: lane j continues
lane i when j starts where i ends, heading within 90 degrees). A scene's map may be built lazily
(:class:`LazySceneMap`), so loading a scene costs nothing unless a map is asked for.
"""

from __future__ import annotations

import warnings
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum, unique
from typing import Any

import numpy as np

from bevtraj.data.schema import DataError, Scene
from bevtraj.typing import NDArray


@unique
class MapType(IntEnum):
    """Polyline categories shared by every source (``Sample.map_types``; padding is OTHER)."""

    LANE = 0
    """Centreline of a vehicle lane (in the lane graph)."""
    BIKE_LANE = 1
    """Centreline of a bicycle lane (in the lane graph)."""
    LINE_BROKEN = 2
    """Broken lane-boundary paint."""
    LINE_SOLID = 3
    """Solid lane-boundary paint (single or double, white or yellow)."""
    ROAD_EDGE = 4
    """Road boundary / curb / median edge."""
    CROSSWALK = 5
    """Crosswalk outline (closed polygon)."""
    OTHER = 6
    """Anything else (stop lines, speed bumps, ...) and padding."""


CENTRELINE_TYPES: frozenset[int] = frozenset({int(MapType.LANE), int(MapType.BIKE_LANE)})
"""Types whose polylines are nodes of the lane graph."""

SUCCESSOR_TOLERANCE_M = 0.25
"""Largest gap between a lane's end and its successor's start for :func:`infer_successors`."""


@dataclass(frozen=True)
class SceneMap:
    """A clean vector map in the world frame.

    Attributes:
        polylines: M polylines, each (L_i, 2) float64 world-frame x, y, L_i >= 2, finite.
        types: (M,) int64 :class:`MapType` values.
        successors: M tuples of polyline indices continuing each centreline (empty for others).
    """

    polylines: tuple[NDArray, ...]
    types: NDArray
    successors: tuple[tuple[int, ...], ...]
    _cache: dict[Any, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        m = len(self.polylines)
        if np.shape(self.types) != (m,) or len(self.successors) != m:
            raise DataError(
                f"vector map: {m} polylines but types {np.shape(self.types)} and {len(self.successors)} "
                "successor lists"
            )
        for i, line in enumerate(self.polylines):
            if line.ndim != 2 or line.shape[1] != 2 or len(line) < 2 or not np.isfinite(line).all():
                raise DataError(f"vector map: polyline {i} must be (L >= 2, 2) finite, got {line.shape}")
        for i, succ in enumerate(self.successors):
            if any(not 0 <= j < m or j == i for j in succ):
                raise DataError(
                    f"vector map: polyline {i} has successors {succ} outside 0..{m - 1} or itself"
                )

    @property
    def num_polylines(self) -> int:
        return len(self.polylines)

    def cached(self, key: Any, build: Callable[[], Any]) -> Any:
        """``build()`` once per ``key`` (derived data such as resampled pieces), then reused."""
        if key not in self._cache:
            self._cache[key] = build()
        return self._cache[key]


def build_scene_map(
    polylines: Sequence[Any],
    types: Sequence[int],
    successors: Sequence[Sequence[int]] | None,
    where: str,
) -> SceneMap:
    """Clean raw polylines into a :class:`SceneMap`; repairs are counted in one warning.

    Args:
        polylines: M array-likes (L_i, >= 2) world-frame points (only x, y are kept).
        types: (M,) :class:`MapType` values.
        successors: Per polyline, indices (into the raw list) of the lanes continuing it; None to
            infer the lane graph from geometry (:func:`infer_successors`).
        where: The scene or file, for messages.

    Returns:
        The cleaned map (polyline indices renumbered after drops; successors follow them).

    Raises:
        DataError: ``types`` or ``successors`` do not have one entry per polyline.
    """
    m = len(polylines)
    if len(types) != m or (successors is not None and len(successors) != m):
        raise DataError(f"{where}: vector map has {m} polylines but {len(types)} types")
    problems: Counter[str] = Counter()
    kept: dict[int, NDArray] = {}
    for i, raw in enumerate(polylines):
        line = _as_polyline(raw)
        if line is None:
            problems["malformed polylines dropped"] += 1
        elif not np.isfinite(line).all():
            problems["polylines with NaN/inf points dropped"] += 1
        else:
            line = _dedupe(line)
            if len(line) < 2:
                problems["polylines with fewer than 2 distinct points dropped"] += 1
            else:
                kept[i] = line
    new_index = {old: k for k, old in enumerate(kept)}
    lines = tuple(kept.values())
    kinds = np.array([int(types[i]) if int(types[i]) in _KNOWN else int(MapType.OTHER) for i in kept])
    kinds = kinds.astype(np.int64).reshape(len(lines))
    if successors is None:
        succ = infer_successors(lines, kinds)
    else:
        succ = []
        for old in kept:
            out: list[int] = []
            if int(kinds[new_index[old]]) in CENTRELINE_TYPES:
                for raw_j in successors[old]:
                    j = new_index.get(int(raw_j), -1) if _is_index(raw_j) else -1
                    if j == new_index[old]:
                        problems["cyclic successors (self-loops) dropped"] += 1
                    elif j < 0 or int(kinds[j]) not in CENTRELINE_TYPES:
                        problems["dangling successors dropped"] += 1
                    elif j not in out:
                        out.append(j)
            succ.append(tuple(out))
    if problems:
        detail = ", ".join(f"{count} {what}" for what, count in sorted(problems.items()))
        warnings.warn(f"{where}: vector map: {detail}", stacklevel=2)
    return SceneMap(lines, kinds, tuple(succ))


def infer_successors(
    polylines: Sequence[NDArray], types: NDArray, tolerance_m: float = SUCCESSOR_TOLERANCE_M
) -> list[tuple[int, ...]]:
    """Lane graph from geometry: j succeeds i when j starts within ``tolerance_m`` of i's end and
    their directions there differ by less than 90 degrees (centrelines only; no self-loops).

    Args:
        polylines: M clean polylines (L_i >= 2, 2).
        types: (M,) :class:`MapType` values.
        tolerance_m: Largest end-to-start gap (metres).

    Returns:
        M tuples of successor indices (ascending).
    """
    m = len(polylines)
    out: list[tuple[int, ...]] = [()] * m
    lanes = [i for i in range(m) if int(types[i]) in CENTRELINE_TYPES]
    if not lanes:
        return out
    ends = np.array([polylines[i][-1] for i in lanes])
    starts = np.array([polylines[i][0] for i in lanes])
    end_dir = np.array([_unit(polylines[i][-1] - polylines[i][-2]) for i in lanes])
    start_dir = np.array([_unit(polylines[i][1] - polylines[i][0]) for i in lanes])
    gap = np.linalg.norm(ends[:, None] - starts[None], axis=2)
    aligned = end_dir @ start_dir.T > 0.0
    link = (gap <= tolerance_m) & aligned
    np.fill_diagonal(link, False)
    for a, i in enumerate(lanes):
        out[i] = tuple(lanes[b] for b in np.flatnonzero(link[a]))
    return out


class LazySceneMap:
    """A scene's map built on first use by ``build(*args)`` (a module-level function), then kept.

    Pickling carries the builder and its arguments, not the built map.
    """

    def __init__(self, build: Callable[..., SceneMap], *args: Any) -> None:
        self.build, self.args = build, args
        self._map: SceneMap | None = None

    def get(self) -> SceneMap:
        if self._map is None:
            self._map = self.build(*self.args)
        return self._map

    def __getstate__(self) -> dict[str, Any]:
        return {"build": self.build, "args": self.args, "_map": None}


def scene_map_of(scene: Scene) -> SceneMap | None:
    """The scene's :class:`SceneMap` (built now when lazy), or None when the scene has no map.

    Raises:
        DataError: The map could not be built (e.g. a map file is missing); the message says why.
    """
    held = scene.vector_map
    if held is None or isinstance(held, SceneMap):
        return held
    return held.get()


def lanes_map(lanes: Sequence[NDArray], where: str) -> SceneMap:
    """A map of vehicle-lane centrelines only (``Scene.lanes``), lane graph from geometry."""
    return build_scene_map(list(lanes), [int(MapType.LANE)] * len(lanes), None, where)


_KNOWN = frozenset(int(t) for t in MapType)


def _as_polyline(raw: Any) -> NDArray | None:
    try:
        line = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if line.ndim != 2 or line.shape[1] < 2:
        return None
    return np.ascontiguousarray(line[:, :2])


def _dedupe(line: NDArray) -> NDArray:
    """Drop consecutive repeated points."""
    keep = np.ones(len(line), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(line, axis=0), axis=1) > 1e-6
    return line[keep]


def _is_index(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _unit(v: NDArray) -> NDArray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v
