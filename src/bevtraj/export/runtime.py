"""An exported ``.onnx`` file as a predictor on onnxruntime (CPU by default).

:class:`OnnxPredictor` feeds a :class:`~bevtraj.data.schema.Batch` to the graph: it checks the batch
as the PyTorch model does (shapes, NaN / inf), pads it to the exported static shapes (agent slots
and LiDAR points with masked entries, which change no output; missing windows with copies of the
last one, whose outputs are dropped), splits batches larger than the exported B, and returns a
:class:`~bevtraj.prediction.Prediction` in the target frame. So ``bevtraj.evaluate`` and
``write_predictions`` accept it like any other predictor.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bevtraj.conventions import FUTURE_STEPS, PAST_STEPS
from bevtraj.data.collate import split_batch
from bevtraj.data.schema import Batch
from bevtraj.export.graph import OUTPUTS, input_names
from bevtraj.export.spec import METADATA_FORMAT, ExportError
from bevtraj.model.validate import validate_batch
from bevtraj.prediction import Prediction


class OnnxPredictor:
    """``predict(batch) -> Prediction`` with an exported graph.

    Args:
        path: A file written by ``bevtraj export``.
        providers: onnxruntime execution providers (default CPU).
        threads: Intra-op threads (0: onnxruntime's default).

    Attributes:
        kind: Input kind of the graph (``none``, ``bev``, ``lidar``).
        batch_size: B, max_agents: N, max_points: P of the exported shapes.
        uses_sensors: Whether batches need LiDAR (kind ``lidar``).

    Raises:
        ExportError: Not a bevtraj ONNX file, or unreadable.
    """

    def __init__(self, path: str | Path, providers: list[str] | None = None, threads: int = 0) -> None:
        import onnxruntime as ort

        self.path = Path(path)
        if not self.path.is_file():
            raise ExportError(f"ONNX file {self.path}: no such file")
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.log_severity_level = 3  # errors only (shape-merge warnings of the pillar scatter)
        try:
            self.session = ort.InferenceSession(
                str(self.path), options, providers=providers or ["CPUExecutionProvider"]
            )
        except Exception as err:  # onnxruntime raises its own exception types
            raise ExportError(f"ONNX file {self.path}: onnxruntime cannot load it ({err})") from None
        meta = self.session.get_modelmeta().custom_metadata_map
        if meta.get("bevtraj_format") != METADATA_FORMAT:
            raise ExportError(f"ONNX file {self.path}: not written by `bevtraj export` ({METADATA_FORMAT})")
        self.metadata: dict[str, str] = dict(meta)
        self.kind = meta["input_kind"]
        self.batch_size = int(meta["batch_size"])
        self.max_agents = int(meta["max_agents"])
        self.max_points = int(meta["max_points"])
        self.bev_shape: tuple[int, ...] = tuple(json.loads(meta["bev_shape"]))
        self.uses_sensors = self.kind == "lidar"
        self.name = f"{meta.get('model', 'bevtraj')}-onnx"

    def predict(self, batch: Batch, bev: torch.Tensor | None = None) -> Prediction:
        """Predict the batch's targets.

        Args:
            batch: B windows (any B; N <= the exported N; for kind ``lidar`` P <= the exported P).
            bev: (B, C_bev, H, W) BEV map for kind ``bev`` (default ``batch.bev_features``, then the
                label raster ``batch.bev_labels``).

        Returns:
            trajs (B, K, T, 5), probs (B, K), goals (B, K, 2), target frame; no aux.

        Raises:
            ExportError: A batch that does not fit the exported shapes, or a missing input.
            ValueError: Wrong shapes or NaN / inf in the batch (as the PyTorch model).
        """
        validate_batch(batch, PAST_STEPS, FUTURE_STEPS)
        if self.kind == "bev":
            bev = self._bev(batch, bev)
        outs: list[list[np.ndarray]] = [[], [], []]
        start = 0
        for part in split_batch(batch, self.batch_size):
            b = part.batch_size
            rows = slice(start, start + b)
            feeds = self._feeds(part, None if bev is None else bev[rows])
            start += b
            for i, value in enumerate(self.session.run(list(OUTPUTS), feeds)):
                outs[i].append(value[:b])
        trajs, probs, goals = (torch.from_numpy(np.concatenate(o)) for o in outs)
        return Prediction(trajs=trajs, probs=probs, goals=goals)

    def _bev(self, batch: Batch, bev: torch.Tensor | None) -> torch.Tensor:
        candidates = (bev, batch.bev_features, batch.bev_labels)
        for value, name in zip(candidates, ("bev", "batch.bev_features", "batch.bev_labels"), strict=True):
            if value is None:
                continue
            if tuple(value.shape[1:]) != self.bev_shape:
                raise ExportError(
                    f"{name} has shape {tuple(value.shape)}, but {self.path} was exported for a BEV of "
                    f"(B, {', '.join(map(str, self.bev_shape))})"
                )
            return value.float()
        raise ExportError(f"{self.path} reads a BEV map: pass bev= or set batch.bev_features")

    def _feeds(self, batch: Batch, bev: torch.Tensor | None) -> dict[str, np.ndarray]:
        n = batch.agents_past.shape[1]
        if n > self.max_agents:
            raise ExportError(
                f"batch has {n} agent slots, more than the {self.max_agents} {self.path} was exported for"
            )
        feeds: dict[str, Any] = {
            "agents_past": _pad(batch.agents_past, self.batch_size, 1, self.max_agents, 0.0),
            "agents_past_valid": _pad(batch.agents_past_valid, self.batch_size, 1, self.max_agents, False),
            "agent_mask": _pad(batch.agent_mask, self.batch_size, 1, self.max_agents, False),
            "target_to_ego": _pad(batch.target_to_ego.float(), self.batch_size),
        }
        if self.kind == "bev":
            assert bev is not None
            feeds["bev"] = _pad(bev, self.batch_size)
        if self.kind == "lidar":
            if batch.lidar is None:
                raise ExportError(f"{self.path} reads LiDAR, but batch.lidar is None")
            mask = batch.lidar_mask
            if mask is None:
                mask = torch.ones(batch.lidar.shape[:2], dtype=torch.bool)
            kept = int(mask.sum(1).max())
            if kept > self.max_points:
                raise ExportError(
                    f"batch.lidar has {kept} points in a sample, more than the {self.max_points} {self.path} "
                    "was exported for (bevtraj export --max-points)"
                )
            lidar, mask = _compact_points(batch.lidar.float(), mask.bool(), self.max_points)
            feeds["lidar"] = _pad(lidar, self.batch_size)
            feeds["lidar_mask"] = _pad(mask, self.batch_size)
        return {name: feeds[name] for name in input_names(self.kind)}


def _pad(
    x: torch.Tensor, b: int, dim: int | None = None, size: int = 0, fill: float | bool = 0.0
) -> np.ndarray:
    """``x`` with axis ``dim`` padded to ``size`` with ``fill``, rows padded to ``b`` (copies of the last)."""
    if dim is not None and x.shape[dim] < size:
        shape = list(x.shape)
        shape[dim] = size - x.shape[dim]
        x = torch.cat((x, torch.full(shape, fill, dtype=x.dtype)), dim=dim)
    if x.shape[0] < b:
        x = torch.cat((x, x[-1:].expand(b - x.shape[0], *x.shape[1:])))
    return x.contiguous().numpy()


def _compact_points(points: torch.Tensor, mask: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, P, 5) points and (B, P) mask -> (B, size, 5) and (B, size) with the kept points first."""
    b = points.shape[0]
    out = torch.zeros(b, size, 5, dtype=points.dtype)
    keep = torch.zeros(b, size, dtype=torch.bool)
    for i in range(b):
        kept = points[i][mask[i]]
        out[i, : len(kept)] = kept
        keep[i, : len(kept)] = True
    return out, keep
