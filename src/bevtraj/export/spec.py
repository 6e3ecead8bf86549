"""The export's fixed facts (file format tag, opsets, default sizes) and its errors; imports nothing heavy."""

from __future__ import annotations

from bevtraj.data.schema import DataError

METADATA_FORMAT = "bevtraj-onnx/1"
"""Value of the ``bevtraj_format`` metadata entry of an exported file."""
DEFAULT_OPSET = 18
"""The LiDAR pillar max-pool needs opset 18 (``ScatterElements`` reduction ``max``)."""
MIN_OPSET, MAX_OPSET = 7, 20
"""Opsets the TorchScript ONNX exporter knows; the model itself needs >= 14 (>= 18 for LiDAR)."""
DEFAULT_MAX_POINTS = 120_000
"""LiDAR points per window of an exported LiDAR graph (one AV2 sweep has about 100,000)."""


class ExportError(DataError):
    """A checkpoint, input kind or batch that cannot be exported or run (the message says why)."""


class OpsetError(ExportError):
    """The requested ONNX opset cannot express an op of the model (the message names both)."""
