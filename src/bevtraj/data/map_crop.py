"""A scene's vector map -> one sample's map tensors: ego-centred crop, target frame, padded.

Every polyline of the :class:`~bevtraj.data.vector_map.SceneMap` is resampled at
``point_spacing_m`` and cut into *pieces* of ``points_per_polyline`` points; consecutive pieces of
one polyline share their joint point, so a lane stays continuous. The lane graph moves to the
pieces: a piece is followed by the next piece of its polyline, and the last piece of a lane by the
first piece of each successor lane. (Pieces are computed once per scene map and reused.)

Per window, a point is kept when it lies inside the square ``|x|, |y| <= range_m`` of the ego frame
at "now" (the paper's fair HD-map setting: +-50 m around the ego); pieces with no kept point are
dropped, the others sorted nearest to the target first (distance of their closest kept point) and
truncated to ``max_polylines``. Successors that were cropped away are dropped. Coordinates are
returned in the target frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bevtraj.data.schema import DataError
from bevtraj.data.vector_map import MapType, SceneMap
from bevtraj.geometry import SE2, resample_uniform
from bevtraj.typing import NDArray


@dataclass(frozen=True)
class VectorMapConfig:
    """How a sample's vector map is cut (``make_sample(vector_map=...)``).

    Attributes:
        range_m: Half side of the ego-centred square crop (metres; ``inf`` for the whole map).
        max_polylines: M, polyline slots per sample.
        points_per_polyline: P, points per polyline slot (>= 2).
        point_spacing_m: Resampling step along every polyline (metres).
        max_successors: S, successor slots per polyline.
    """

    range_m: float = 50.0
    max_polylines: int = 256
    points_per_polyline: int = 20
    point_spacing_m: float = 1.0
    max_successors: int = 4

    def __post_init__(self) -> None:
        if not self.range_m > 0:
            raise DataError(f"vector map: range_m must be > 0, got {self.range_m}")
        if self.max_polylines < 1 or self.points_per_polyline < 2 or self.max_successors < 1:
            raise DataError(
                "vector map: max_polylines and max_successors must be >= 1 and points_per_polyline >= 2"
            )
        if not (self.point_spacing_m > 0 and np.isfinite(self.point_spacing_m)):
            raise DataError(
                f"vector map: point_spacing_m must be a finite number > 0, got {self.point_spacing_m}"
            )


@dataclass(frozen=True)
class Pieces:
    """A scene map cut into fixed-size pieces (world frame).

    Attributes:
        points: (Q, P, 2) float64 world x, y (padding repeats the last point).
        valid: (Q, P) bool.
        types: (Q,) int64 :class:`MapType`.
        successors: Q tuples of piece indices.
        center: (Q, 2) midpoint of each piece's bounding box; radius: (Q,) its half diagonal.
    """

    points: NDArray
    valid: NDArray
    types: NDArray
    successors: tuple[tuple[int, ...], ...]
    center: NDArray
    radius: NDArray


def scene_pieces(scene_map: SceneMap, config: VectorMapConfig) -> Pieces:
    """The pieces of ``scene_map`` for ``config``'s spacing and size (computed once per map)."""
    key = ("pieces", config.point_spacing_m, config.points_per_polyline)
    pieces: Pieces = scene_map.cached(key, lambda: _cut(scene_map, config))
    return pieces


def crop_vector_map(
    scene_map: SceneMap, ego_world: SE2, target_world: SE2, config: VectorMapConfig
) -> dict[str, NDArray]:
    """One window's map tensors.

    Args:
        scene_map: The scene's map (world frame).
        ego_world: Pose of the ego at "now" in the world (the crop's centre and axes).
        target_world: Pose of the target frame in the world (the output frame).
        config: Crop range and tensor sizes.

    Returns:
        ``map_polylines`` (M, P, 2) float32 target-frame x, y (0 where invalid),
        ``map_points_valid`` (M, P) bool, ``map_types`` (M,) int64 (OTHER for padding),
        ``map_mask`` (M,) bool, ``map_successors`` (M, S) int64 slot indices (-1 = none).
    """
    m, p, s = config.max_polylines, config.points_per_polyline, config.max_successors
    out = {
        "map_polylines": np.zeros((m, p, 2), dtype=np.float32),
        "map_points_valid": np.zeros((m, p), dtype=bool),
        "map_types": np.full(m, int(MapType.OTHER), dtype=np.int64),
        "map_mask": np.zeros(m, dtype=bool),
        "map_successors": np.full((m, s), -1, dtype=np.int64),
    }
    pieces = scene_pieces(scene_map, config)
    if len(pieces.types) == 0:
        return out
    ego_pos = np.array([ego_world.x, ego_world.y])
    near = np.linalg.norm(pieces.center - ego_pos, axis=1) <= pieces.radius + config.range_m * np.sqrt(2)
    rows = np.flatnonzero(near)
    world_to_ego = ego_world.inverse()
    in_ego = world_to_ego.apply_points(pieces.points[rows])
    inside = pieces.valid[rows] & (np.abs(in_ego) <= config.range_m).all(axis=-1)
    has = inside.any(axis=1)
    rows, inside = rows[has], inside[has]
    if len(rows) == 0:
        return out
    in_target = target_world.inverse().apply_points(pieces.points[rows])
    dist = np.where(inside, np.linalg.norm(in_target, axis=-1), np.inf).min(axis=1)
    order = np.lexsort((rows, dist))[:m]
    rows, inside, in_target = rows[order], inside[order], in_target[order]
    k = len(rows)
    out["map_polylines"][:k] = np.where(inside[..., None], in_target, 0.0)
    out["map_points_valid"][:k] = inside
    out["map_types"][:k] = pieces.types[rows]
    out["map_mask"][:k] = True
    slot = {int(q): i for i, q in enumerate(rows)}
    for i, q in enumerate(rows):
        succ = [slot[j] for j in pieces.successors[int(q)] if j in slot][:s]
        out["map_successors"][i, : len(succ)] = succ
    return out


def _cut(scene_map: SceneMap, config: VectorMapConfig) -> Pieces:
    p = config.points_per_polyline
    points: list[NDArray] = []
    valid: list[NDArray] = []
    types: list[int] = []
    first: list[int] = []
    last: list[int] = []
    succ: list[list[int]] = []
    for i, line in enumerate(scene_map.polylines):
        if int(scene_map.types[i]) == int(MapType.CROSSWALK) and not np.allclose(line[0], line[-1]):
            line = np.concatenate((line, line[:1]))
        dense = resample_uniform(line, config.point_spacing_m)
        first.append(len(points))
        for start in range(0, max(len(dense) - 1, 1), p - 1):
            chunk = dense[start : start + p]
            pad = np.repeat(chunk[-1:], p - len(chunk), axis=0)
            points.append(np.concatenate((chunk, pad)))
            valid.append(np.arange(p) < len(chunk))
            types.append(int(scene_map.types[i]))
            succ.append([len(points)])  # the next piece of this polyline (fixed below for the last)
        succ[-1] = []
        last.append(len(points) - 1)
    for i, nexts in enumerate(scene_map.successors):
        succ[last[i]] = [first[j] for j in nexts]
    pts = np.stack(points) if points else np.zeros((0, p, 2))
    ok = np.stack(valid) if valid else np.zeros((0, p), dtype=bool)
    lo, hi = pts.min(axis=1), pts.max(axis=1)
    return Pieces(
        points=pts,
        valid=ok,
        types=np.array(types, dtype=np.int64),
        successors=tuple(tuple(x) for x in succ),
        center=(lo + hi) / 2,
        radius=np.linalg.norm(hi - lo, axis=1) / 2,
    )
