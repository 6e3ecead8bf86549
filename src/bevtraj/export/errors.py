"""The errors of ``bevtraj export`` and the ONNX runtime: one line naming the culprit."""

from __future__ import annotations

from bevtraj.data.schema import DataError


class ExportError(DataError):
    """A checkpoint, input kind or batch that cannot be exported or run (the message says why)."""


class OpsetError(ExportError):
    """The requested ONNX opset cannot express an op of the model (the message names both)."""
