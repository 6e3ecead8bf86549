"""``bevtraj export CKPT --out model.onnx``: a trained checkpoint as an ONNX graph.

The graph (:class:`~bevtraj.export.graph.ExportGraph`) has static shapes: B = ``batch_size``
windows, N = the checkpoint's ``data.max_agents`` agent slots, P = ``max_points`` LiDAR points
(kind ``lidar``) and the BEV grid of the checkpoint (kind ``bev``). The
:class:`~bevtraj.export.runtime.OnnxPredictor` pads smaller batches to these shapes (padded agent
slots and points are masked, so they change nothing) and splits larger ones. The shapes, the input
kind and the checkpoint's configuration are stored in the file's metadata (:data:`METADATA_FORMAT`).

The camera lift-splat is not exported: its frustum geometry inverts every camera's intrinsics and
image-augmentation matrix (``torch.linalg.inv``), which no standard ONNX operator expresses (the
exporter stops at ``aten::linalg_inv``). A camera or fused checkpoint exports with ``--input bev``
(its sensor encoder then runs in PyTorch, :meth:`~bevtraj.train.predictor.CheckpointPredictor.bev`).
"""

from __future__ import annotations

import json
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from bevtraj.conventions import CURRENT_INDEX, NUM_AGENT_FEATURES, PAST_STEPS, AgentFeature
from bevtraj.export.graph import INPUT_KINDS, OUTPUTS, ExportGraph, input_names
from bevtraj.export.spec import (
    DEFAULT_MAX_POINTS,
    DEFAULT_OPSET,
    MAX_OPSET,
    METADATA_FORMAT,
    MIN_OPSET,
    ExportError,
    OpsetError,
)
from bevtraj.export.symbolics import bevtraj_symbolics
from bevtraj.train.checkpoint import atomic_write_bytes
from bevtraj.train.config import to_dict
from bevtraj.train.predictor import CheckpointPredictor

CAMERA_MODES = ("fused", "camera")


@dataclass(frozen=True)
class ExportInfo:
    """What was exported.

    Attributes:
        path: The written ``.onnx`` file.
        kind: Input kind (``none``, ``bev``, ``lidar``).
        opset: ONNX opset.
        inputs: Input name -> static shape.
        seconds: Wall time of the export.
        metadata: The metadata stored in the file (strings).
    """

    path: Path
    kind: str
    opset: int
    inputs: dict[str, tuple[int, ...]]
    seconds: float
    metadata: dict[str, str]


def choose_kind(predictor: CheckpointPredictor, requested: str = "auto") -> str:
    """The input kind to export: ``requested``, checked against the checkpoint, or the natural one.

    ``auto`` is ``none`` without BEV, ``lidar`` for a LiDAR-only encoder, ``bev`` for the
    ``precomputed`` / ``labels`` encoders; a camera or fused checkpoint must ask for ``bev``.

    Raises:
        ExportError: A kind the checkpoint cannot provide (e.g. ``lidar`` for a checkpoint without a
            sensor encoder, or with a camera one), or an unknown kind.
    """
    where = f"checkpoint {predictor.path}"
    if requested not in (*INPUT_KINDS, "auto"):
        raise ExportError(f"unknown --input {requested!r}; choose from auto, {', '.join(INPUT_KINDS)}")
    cfg = predictor.config
    if not predictor.uses_bev:
        what = "the MLP baseline" if cfg.architecture == "mlp" else "trajectory-only: model.use_bev false"
        if requested in ("auto", "none"):
            return "none"
        raise ExportError(f"{where} has no BEV input or sensor encoder ({what}); use --input none")
    mode = cfg.sensor.mode
    if requested == "none":
        raise ExportError(f"{where} reads a BEV map (sensor.mode {mode!r}); use --input bev or lidar")
    if requested == "bev" or (requested == "auto" and mode in ("precomputed", "labels")):
        return "bev"
    if mode == "lidar":
        return "lidar"
    if mode in CAMERA_MODES:
        raise ExportError(
            f"{where}: the camera lift-splat (sensor.mode {mode!r}) has no ONNX export (it inverts camera "
            "matrices, which no ONNX operator does); export --input bev and run its sensor encoder in "
            "PyTorch, or train a LiDAR-only model (sensor.mode=lidar)"
        )
    raise ExportError(
        f"{where} has no sensor encoder that reads sensors (sensor.mode {mode!r}); --input lidar needs "
        "a LiDAR checkpoint (sensor.mode=lidar); use --input bev"
    )


def bev_shape(predictor: CheckpointPredictor) -> tuple[int, int, int]:
    """(C_bev, H, W) of the BEV map the model reads."""
    cfg = predictor.config
    size = cfg.sensor.bev_size if getattr(predictor.model, "sensor_encoder", None) is not None else None
    size = size or cfg.model.bev_size
    return cfg.model.bev_channels, size, size


def example_inputs(
    predictor: CheckpointPredictor, kind: str, batch_size: int, max_points: int
) -> dict[str, torch.Tensor]:
    """Deterministic inputs of the exported shapes: every agent slot moving straight, every point kept.

    Only their shapes and validity matter to the traced graph (the values are not baked in).
    """
    n = predictor.config.data.max_agents
    gen = torch.Generator().manual_seed(0)
    t = (torch.arange(PAST_STEPS, dtype=torch.float32) - CURRENT_INDEX) * 0.1
    past = torch.zeros(batch_size, n, PAST_STEPS, NUM_AGENT_FEATURES)
    speed = 2.0 + 10.0 * torch.rand(batch_size, n, 1, generator=gen)
    offset = 40.0 * (torch.rand(batch_size, n, 1, 2, generator=gen) - 0.5)
    past[..., AgentFeature.X] = speed * t + offset[..., 0]
    past[..., AgentFeature.Y] = offset[..., 1]
    past[..., AgentFeature.VX] = speed
    past[..., AgentFeature.COS_HEADING] = 1.0
    past[..., AgentFeature.LENGTH] = 4.5
    past[..., AgentFeature.WIDTH] = 1.9
    past[..., AgentFeature.HEIGHT] = 1.6
    past[..., AgentFeature.TYPE_VEHICLE] = 1.0
    past[..., AgentFeature.TIME_OFFSET] = t
    past[:, 0, :, AgentFeature.IS_TARGET] = 1.0
    inputs = {
        "agents_past": past,
        "agents_past_valid": torch.ones(batch_size, n, PAST_STEPS, dtype=torch.bool),
        "agent_mask": torch.ones(batch_size, n, dtype=torch.bool),
        "target_to_ego": torch.zeros(batch_size, 3),
    }
    if kind == "bev":
        inputs["bev"] = torch.rand(batch_size, *bev_shape(predictor), generator=gen)
    if kind == "lidar":
        r = 0.8 * predictor.config.sensor.bev_range_m
        points = torch.rand(batch_size, max_points, 5, generator=gen)
        points[..., :2] = (2.0 * points[..., :2] - 1.0) * r
        points[..., 2] = 2.0 * points[..., 2] - 0.5
        points[..., 4] = 0.0
        inputs["lidar"] = points
        inputs["lidar_mask"] = torch.ones(batch_size, max_points, dtype=torch.bool)
    return inputs


def export_onnx(
    checkpoint: str | Path,
    out: str | Path,
    *,
    kind: str = "auto",
    opset: int = DEFAULT_OPSET,
    batch_size: int = 1,
    max_points: int = DEFAULT_MAX_POINTS,
) -> ExportInfo:
    """Export a checkpoint's model to ONNX (see the module docstring).

    Args:
        checkpoint: A ``bevtraj train`` checkpoint.
        out: The ``.onnx`` file to write (atomically).
        kind: ``auto``, ``none``, ``bev`` or ``lidar`` (:func:`choose_kind`).
        opset: ONNX opset (the model needs >= 14; the LiDAR path >= 18).
        batch_size: B of the exported graph.
        max_points: P of the exported graph (kind ``lidar``).

    Returns:
        The :class:`ExportInfo`.

    Raises:
        CheckpointError: The checkpoint cannot be read.
        ExportError: A kind the checkpoint cannot provide, bad sizes.
        OpsetError: An opset outside the exporter's range, or one that cannot express an op.
    """
    import onnx

    start = time.perf_counter()
    if not MIN_OPSET <= opset <= MAX_OPSET:
        raise OpsetError(f"--opset {opset} is outside the exporter's range {MIN_OPSET}..{MAX_OPSET}")
    if batch_size < 1 or max_points < 1:
        raise ExportError(f"--batch-size and --max-points must be >= 1, got {batch_size}, {max_points}")
    predictor = CheckpointPredictor(checkpoint)
    kind = choose_kind(predictor, kind)
    inputs = example_inputs(predictor, kind, batch_size, max_points)
    graph = ExportGraph(predictor.model, kind).eval()
    names = input_names(kind)
    scratch = tempfile.TemporaryDirectory(prefix="bevtraj-export-")
    traced = Path(scratch.name) / "graph.onnx"
    try:
        # No torch.no_grad() here: it would switch nn.TransformerEncoderLayer to its fused fast path,
        # an op the ONNX exporter does not know.
        with bevtraj_symbolics(opset), warnings.catch_warnings():
            # The tracer warns about every Python-level shape / validity check; they are expected.
            warnings.simplefilter("ignore")
            torch.onnx.export(
                graph,
                tuple(inputs[name] for name in names),
                str(traced),
                dynamo=False,
                opset_version=opset,
                input_names=list(names),
                output_names=list(OUTPUTS),
                do_constant_folding=True,
            )
    except torch.onnx.errors.UnsupportedOperatorError as err:
        raise OpsetError(f"ONNX opset {opset} cannot express the model: {_first_line(err)}") from None
    except RuntimeError as err:
        cause = _opset_cause(err)
        if cause is not None:
            raise cause from None
        raise
    else:
        model = onnx.load(str(traced))
    finally:
        scratch.cleanup()
    metadata = {
        "bevtraj_format": METADATA_FORMAT,
        "input_kind": kind,
        "batch_size": str(batch_size),
        "max_agents": str(predictor.config.data.max_agents),
        "max_points": str(max_points if kind == "lidar" else 0),
        "bev_shape": json.dumps(list(bev_shape(predictor)) if kind == "bev" else []),
        "num_modes": str(predictor.config.model.num_modes),
        "model": predictor.name,
        "checkpoint": str(checkpoint),
        "global_step": str(predictor.global_step),
        "config": json.dumps(to_dict(predictor.config)),
    }
    for key, value in metadata.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    path = Path(out)
    atomic_write_bytes(path, model.SerializeToString())
    shapes = {name: tuple(inputs[name].shape) for name in names}
    return ExportInfo(path, kind, opset, shapes, time.perf_counter() - start, metadata)


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _opset_cause(err: BaseException) -> OpsetError | None:
    """The :class:`OpsetError` raised by a translation, when the exporter wrapped it."""
    seen: set[int] = set()
    current: BaseException | None = err
    while current is not None and id(current) not in seen:
        if isinstance(current, OpsetError):
            return current
        seen.add(id(current))
        current = current.__cause__ or current.__context__
    return None


def verify_onnx(path: str | Path, checkpoint: str | Path) -> dict[str, float]:
    """Max absolute difference per output between onnxruntime and PyTorch on the export's example inputs.

    Args:
        path: The exported file.
        checkpoint: The checkpoint it was exported from.

    Returns:
        Output name (``trajs``, ``probs``, ``goals``) -> max |onnxruntime - PyTorch|.
    """
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    meta = session.get_modelmeta().custom_metadata_map
    predictor = CheckpointPredictor(checkpoint)
    kind = meta["input_kind"]
    inputs = example_inputs(predictor, kind, int(meta["batch_size"]), max(1, int(meta["max_points"])))
    names = input_names(kind)
    with torch.no_grad():
        expected = ExportGraph(predictor.model, kind).eval()(*(inputs[n] for n in names))
    got = session.run(list(OUTPUTS), {n: inputs[n].numpy() for n in names})
    return {
        name: float((torch.from_numpy(g) - e).abs().max())
        for name, g, e in zip(OUTPUTS, got, expected, strict=True)
    }
