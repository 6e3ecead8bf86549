"""Deployment: ONNX export of a trained checkpoint (``bevtraj export``) and an onnxruntime predictor.

* :func:`bevtraj.export.onnx_export.export_onnx`: checkpoint -> ``.onnx`` (input kinds ``none``,
  ``bev``, ``lidar``; see :mod:`bevtraj.export.graph`), checked with onnx's checker.
* :class:`bevtraj.export.runtime.OnnxPredictor`: the ``.onnx`` file as a predictor
  (``predict(batch) -> Prediction``) on onnxruntime, padding batches to the exported shapes.

Needs the ``export`` extra (``pip install -e '.[export]'``: onnx, onnxruntime). docs/export.md.
"""
