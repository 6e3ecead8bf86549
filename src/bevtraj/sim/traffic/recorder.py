"""What the traffic records: each agent's type, size and pose per step, and the ``Tracks`` built from it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from bevtraj.sim.scenery import Boxes
from bevtraj.sim.traffic.junctions import NO_SIGNALS, Signals
from bevtraj.typing import NDArrayB, NDArrayF


@dataclass
class Tracks:
    """Every agent of a scene over T steps (see ``Scene`` for the layout).

    Attributes:
        types: (A,) AgentType; sizes: (A, 3); positions: (A, T, 2); headings: (A, T); valid: (A, T).
        ego: Row of the ego; parked: (A,) True for parked cars.
        heavy: Heavy traffic.
        signals: The traffic lights the vehicles obeyed.
    """

    types: npt.NDArray[np.int64]
    sizes: NDArrayF
    positions: NDArrayF
    headings: NDArrayF
    valid: NDArrayB
    ego: int
    parked: NDArrayB
    heavy: bool
    signals: Signals = NO_SIGNALS

    def boxes_at(
        self,
        t: int,
        include_ego: bool = False,
        material: npt.NDArray[np.uint8] | None = None,
        color: NDArrayF | None = None,
    ) -> Boxes:
        """The boxes of every agent that exists at step ``t`` (instance = agent row).

        Args:
            t: Step.
            include_ego: Also the ego's box.
            material: (A,) ``Material`` code of every agent (zeros if None).
            color: (A, 3) base colour of every agent (zeros if None).
        """
        rows = np.flatnonzero(self.valid[:, t])
        if not include_ego:
            rows = rows[rows != self.ego]
        return Boxes(
            self.positions[rows, t],
            self.headings[rows, t],
            self.sizes[rows, :2] / 2,
            np.column_stack((np.zeros(len(rows)), self.sizes[rows, 2])),
            material[rows] if material is not None else np.zeros(len(rows), np.uint8),
            rows.astype(np.int64),
            color[rows] if color is not None else np.zeros((len(rows), 3), np.float32),
        )


@dataclass
class TrackRecorder:
    """Rows of agents as they appear (parked cars, the ego, traffic, pedestrians, spawned vehicles),
    each with its pose at every one of ``num_steps`` steps and where it is valid."""

    num_steps: int
    types: list[int] = field(default_factory=list)
    sizes: list[tuple[float, float, float]] = field(default_factory=list)
    positions: list[NDArrayF] = field(default_factory=list)
    headings: list[NDArrayF] = field(default_factory=list)
    valid: list[NDArrayB] = field(default_factory=list)
    parked: list[bool] = field(default_factory=list)

    def new_row(self, kind: int, size: tuple[float, float, float], parked: bool = False) -> int:
        """Add an agent (valid nowhere yet); returns its row."""
        T = self.num_steps
        self.types.append(kind)
        self.sizes.append(size)
        self.positions.append(np.zeros((T, 2)))
        self.headings.append(np.zeros(T))
        self.valid.append(np.zeros(T, dtype=bool))
        self.parked.append(parked)
        return len(self.types) - 1

    def record(self, row: int, t: int, xy: npt.ArrayLike, heading: float) -> None:
        """Agent ``row`` is at ``xy`` with ``heading`` at step ``t``."""
        self.positions[row][t] = xy
        self.headings[row][t] = heading
        self.valid[row][t] = True

    def record_span(self, row: int, xy: NDArrayF, heading: NDArrayF) -> None:
        """Agent ``row`` is at ``xy[t]`` (n, 2) with ``heading[t]`` (n,) for steps 0 .. n - 1."""
        n = len(xy)
        self.positions[row][:n] = xy
        self.headings[row][:n] = heading
        self.valid[row][:n] = True

    def hold(self, row: int, xy: npt.ArrayLike, heading: float) -> None:
        """Agent ``row`` stands at ``xy`` with ``heading`` over the whole scene."""
        self.positions[row][:] = xy
        self.headings[row][:] = heading
        self.valid[row][:] = True

    def parked_rows(self) -> list[int]:
        return [i for i, p in enumerate(self.parked) if p]

    def tracks(self, ego: int, heavy: bool, signals: Signals = NO_SIGNALS) -> Tracks:
        return Tracks(
            np.asarray(self.types, dtype=np.int64),
            np.asarray(self.sizes, dtype=np.float64).reshape(-1, 3),
            np.stack(self.positions),
            np.stack(self.headings),
            np.stack(self.valid),
            ego,
            np.asarray(self.parked, dtype=bool),
            heavy,
            signals,
        )
