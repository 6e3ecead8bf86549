"""A real detector + tracker's output as perceived agent histories (the paper's "E2E" occupancy row).

File format: CSV with a header row and one row per (track, step)::

    scene,step,track_id,type,x,y,heading,length,width
    scene-0103,0,17,vehicle,601.20,1640.31,1.571,4.52,1.93

* ``scene``: the scene name of the source (e.g. ``scene-0103``, ``sim-val-00003``);
* ``step``: the scene's 10 Hz step index (a 2 Hz tracker writes every 5th step: gaps of at most
  ``max_gap_steps`` steps inside a track are filled by linear interpolation, headings unwrapped);
* ``track_id``: any string, unique per track within the scene;
* ``type``: ``vehicle``, ``pedestrian``, ``cyclist`` or ``other`` (or the ``AgentType`` code);
* ``x``, ``y``, ``heading``: the box centre and yaw in the scene's world frame (metres, radians);
* ``length``, ``width``: box size (metres); an optional ``height`` column is read when present.

:meth:`TrackerOutput.perceive` replaces a scene's agents by the tracks of that scene, keeping the
ego (ego motion comes from odometry, not from the tracker), the timestamps, sensors, labels and tags.
"""

from __future__ import annotations

import csv
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from bevtraj.conventions import AgentType
from bevtraj.data.schema import DataError, Scene
from bevtraj.typing import NDArray

COLUMNS: tuple[str, ...] = ("scene", "step", "track_id", "type", "x", "y", "heading", "length", "width")
"""Required columns (``height`` is optional)."""
DEFAULT_HEIGHT_M = 1.6
_TYPES = {t.name.lower(): int(t) for t in AgentType} | {str(int(t)): int(t) for t in AgentType}

Row = tuple[int, str, int, float, float, float, float, float, float]
"""step, track id, type, x, y, heading, length, width, height."""


class TrackerOutput:
    """The tracks of one CSV file (see the module docstring), by scene.

    Args:
        path: The CSV file.
        max_gap_steps: Longest gap (steps) inside a track that is interpolated (5 = 2 Hz output).

    Raises:
        DataError: A missing file, a missing column, or a bad value (naming the file and line).
    """

    def __init__(self, path: str | Path, max_gap_steps: int = 5) -> None:
        self.path = Path(path)
        self.max_gap_steps = max_gap_steps
        if not self.path.is_file():
            raise DataError(f"tracker output {self.path} not found")
        self.rows: dict[str, list[Row]] = {}
        with self.path.open(newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise DataError(f"tracker output {self.path}: missing column(s) {', '.join(missing)}")
            for line, record in enumerate(reader, start=2):
                self.rows.setdefault(record["scene"], []).append(self._row(record, line))

    def _row(self, record: dict[str, str], line: int) -> Row:
        where = f"tracker output {self.path} line {line}"
        kind = _TYPES.get(str(record["type"]).strip().lower())
        if kind is None:
            raise DataError(f"{where}: unknown type {record['type']!r} (vehicle, pedestrian, cyclist, other)")
        try:
            step = int(record["step"])
            values = [float(record[c]) for c in ("x", "y", "heading", "length", "width")]
            height = float(record.get("height") or DEFAULT_HEIGHT_M)
        except (TypeError, ValueError):
            raise DataError(f"{where}: step must be an integer and x .. width numbers") from None
        if step < 0 or not all(math.isfinite(v) for v in (*values, height)) or min(values[3:]) <= 0:
            raise DataError(f"{where}: need step >= 0, finite values and positive length / width")
        return (step, str(record["track_id"]), kind, *values, height)  # type: ignore[return-value]

    @property
    def scenes(self) -> set[str]:
        return set(self.rows)

    def check_scenes(self, names: list[str]) -> None:
        """Refuse a split whose scenes the file does not cover (before any work is done)."""
        missing = sorted(set(names) - self.scenes)
        if missing:
            listed = ", ".join(missing[:3]) + (", ..." if len(missing) > 3 else "")
            raise DataError(f"tracker output {self.path} has no tracks for {len(missing)} scene(s): {listed}")

    def perceive(self, scene: Scene) -> Scene:
        """``scene`` with its agents replaced by this file's tracks of it (the ego kept).

        Raises:
            DataError: The file has no rows for the scene, a step lies outside it, or a track has
                two rows at one step.
        """
        rows = self.rows.get(scene.name)
        if rows is None:
            raise DataError(f"tracker output {self.path} has no tracks for scene {scene.name!r}")
        t = scene.num_steps
        tracks: dict[str, list[Row]] = {}
        for row in rows:
            if row[0] >= t:
                raise DataError(
                    f"tracker output {self.path}: step {row[0]} is outside {scene.name} ({t} steps)"
                )
            tracks.setdefault(row[1], []).append(row)
        ids = sorted(tracks)
        n = len(ids)
        pos, heads, valid = np.zeros((n, t, 2)), np.zeros((n, t)), np.zeros((n, t), dtype=bool)
        types, sizes = np.zeros(n, dtype=np.int64), np.zeros((n, 3))
        for i, track_id in enumerate(ids):
            track = sorted(tracks[track_id])
            steps = np.array([r[0] for r in track])
            if len(np.unique(steps)) != len(steps):
                raise DataError(f"tracker output {self.path}: track {track_id!r} has two rows at one step")
            values = np.array([r[3:6] for r in track], dtype=np.float64)
            pos[i], heads[i], valid[i] = _fill_gaps(steps, values, t, self.max_gap_steps)
            types[i] = np.bincount([r[2] for r in track]).argmax()
            sizes[i] = np.median(np.array([r[6:9] for r in track]), axis=0)
        e = scene.ego_index
        ego_id = scene.agent_ids[e]
        if ego_id in ids:
            raise DataError(f"tracker output {self.path}: track id {ego_id!r} clashes with the ego's id")
        return replace(
            scene,
            agent_ids=(*ids, ego_id),
            agent_types=np.concatenate((types, [int(scene.agent_types[e])])),
            sizes=np.concatenate((sizes, np.asarray(scene.sizes, dtype=np.float64)[e][None])),
            positions=np.concatenate((pos, np.asarray(scene.positions, dtype=np.float64)[e][None])),
            headings=np.concatenate((heads, np.asarray(scene.headings, dtype=np.float64)[e][None])),
            valid=np.concatenate((valid, np.asarray(scene.valid, dtype=bool)[e][None])),
            ego_index=n,
        )


def _fill_gaps(
    steps: NDArray, values: NDArray, length: int, max_gap: int
) -> tuple[NDArray, NDArray, NDArray]:
    """Per-step (x, y), heading and validity of one track, gaps up to ``max_gap`` interpolated."""
    pos, heads, valid = np.zeros((length, 2)), np.zeros(length), np.zeros(length, dtype=bool)
    yaw = np.unwrap(values[:, 2])
    for k in range(len(steps)):
        pos[steps[k]], heads[steps[k]], valid[steps[k]] = values[k, :2], yaw[k], True
        if k + 1 < len(steps) and 1 < steps[k + 1] - steps[k] <= max_gap:
            span = np.arange(steps[k] + 1, steps[k + 1])
            w = ((span - steps[k]) / (steps[k + 1] - steps[k]))[:, None]
            pos[span] = (1 - w) * values[k, :2] + w * values[k + 1, :2]
            heads[span] = (1 - w[:, 0]) * yaw[k] + w[:, 0] * yaw[k + 1]
            valid[span] = True
    return pos, np.angle(np.exp(1j * heads)), valid
