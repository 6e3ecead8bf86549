"""ONNX translations of the few aten ops the TorchScript exporter gets wrong or lacks for BEVTraj.

Registered only for the duration of an export (:func:`bevtraj_symbolics`), never globally:

* ``aten::atanh`` (the BDA reference refinement in inverse-sigmoid / atanh space): missing in the
  exporter; ONNX ``Atanh`` (opset 9).
* ``aten::eye`` with a bool dtype (the "itself first" mask of the k-NN local attention): the
  exporter emits a bool ``EyeLike``, which onnxruntime has no kernel for; here a float ``EyeLike``
  cast to the requested type.
* ``aten::__iand_`` (``keep &= ...`` in the LiDAR point selection): missing; ONNX ``And``.
* ``aten::index_add`` (pillar point counts and sums): the exporter's version silently drops
  repeated indices (``ScatterElements`` without a reduction); here ``ScatterElements`` with
  ``reduction="add"`` (opset 16).
* ``aten::scatter_reduce`` (the pillar max-pool): the exporter accepts ``amax`` below opset 18,
  where ONNX cannot express it; here plain ``ScatterElements`` with the reduction, refused below
  the opset that defines it.
* ``aten::bincount`` (points kept per sample): missing; a ``ScatterElements`` add (opset 16).
* ``aten::batch_norm`` in eval mode without affine weights (the LiDAR input standardisation): the
  exporter needs the channel count from shape inference, which is lost after the data-dependent
  point selection; here the count comes from the running statistics.

Every translation computes exactly what the aten op computes (the export tests compare onnxruntime
with PyTorch on real data); an op the requested opset cannot express raises :class:`OpsetError`
naming the op and the opset it needs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import torch

from bevtraj.export.spec import OpsetError

ONNX_BOOL, ONNX_FLOAT = 9, 1
_TORCH_TO_ONNX = {11: ONNX_BOOL, 6: ONNX_FLOAT, 7: 11, 4: 7, 3: 6}  # torch ScalarType -> ONNX dtype
_REDUCTIONS = {"sum": ("add", 16), "prod": ("mul", 16), "amax": ("max", 18), "amin": ("min", 18)}


def _const(value: Any) -> Any:
    """The Python value of a constant graph input (None for ``prim::Constant`` None)."""
    node = value.node()
    if node.mustBeNone():
        return None
    kind = node.kindOf("value")
    if kind == "t":
        return node.t("value").item()
    return {"f": node.f, "s": node.s, "i": node.i}[kind]("value")


def _need(g: Any, op: str, opset: int) -> None:
    if g.opset < opset:
        raise OpsetError(f"ONNX opset {g.opset} cannot express {op}; it needs opset >= {opset} (--opset)")


def _atanh(g: Any, x: Any) -> Any:
    return g.op("Atanh", x)


def _eye(g: Any, n: Any, *rest: Any) -> Any:
    # aten::eye(n, dtype, layout, device, pin_memory) or aten::eye(n, m, dtype, layout, device, pin_memory)
    m, dtype = (rest[0], rest[1]) if len(rest) == 5 else (n, rest[0])
    one = g.op("Constant", value_t=torch.tensor([1], dtype=torch.int64))
    shape = g.op("Concat", g.op("Reshape", n, one), g.op("Reshape", m, one), axis_i=0)
    eye = g.op("EyeLike", g.op("ConstantOfShape", shape, value_t=torch.tensor([0.0])))
    scalar_type = _const(dtype)
    if scalar_type is None or _TORCH_TO_ONNX.get(int(scalar_type)) == ONNX_FLOAT:
        return eye
    if int(scalar_type) not in _TORCH_TO_ONNX:
        raise OpsetError(f"aten::eye with torch dtype code {scalar_type} is not translated")
    return g.op("Cast", eye, to_i=_TORCH_TO_ONNX[int(scalar_type)])


def _iand(g: Any, a: Any, b: Any) -> Any:
    return g.op("And", a, b)


def _index_add(g: Any, data: Any, dim: Any, index: Any, source: Any, alpha: Any = None) -> Any:
    _need(g, "aten::index_add (ScatterElements reduction='add')", 16)
    if alpha is not None and _const(alpha) not in (None, 1):
        raise OpsetError("aten::index_add with alpha != 1 is not translated")
    rank = source.type().dim()
    if rank is None:
        raise OpsetError("aten::index_add of a tensor of unknown rank is not translated")
    axis = int(_const(dim))
    shape = [1] * rank
    shape[axis] = -1
    idx = g.op("Reshape", index, g.op("Constant", value_t=torch.tensor(shape, dtype=torch.int64)))
    idx = g.op("Expand", idx, g.op("Shape", source))
    return g.op("ScatterElements", data, idx, source, axis_i=axis, reduction_s="add")


def _scatter_reduce(g: Any, data: Any, dim: Any, index: Any, src: Any, reduce: Any, include_self: Any) -> Any:
    name = str(_const(reduce))
    if name not in _REDUCTIONS or not _const(include_self):
        flag = _const(include_self)
        raise OpsetError(f"aten::scatter_reduce({name!r}, include_self={flag}) has no ONNX form")
    onnx_name, opset = _REDUCTIONS[name]
    _need(g, f"aten::scatter_reduce {name!r} (ScatterElements reduction={onnx_name!r})", opset)
    return g.op("ScatterElements", data, index, src, axis_i=int(_const(dim)), reduction_s=onnx_name)


def _bincount(g: Any, x: Any, weights: Any, minlength: Any) -> Any:
    _need(g, "aten::bincount (ScatterElements reduction='add')", 16)
    if _const(weights) is not None:
        raise OpsetError("aten::bincount with weights is not translated")
    one = g.op("Constant", value_t=torch.tensor([1], dtype=torch.int64))
    # length = max(minlength, max(x) + 1), also for an empty x
    last = g.op("Sub", g.op("Reshape", minlength, one), one)
    size = g.op("Add", g.op("ReduceMax", g.op("Concat", x, last, axis_i=0), keepdims_i=1), one)
    zeros = g.op("ConstantOfShape", size, value_t=torch.tensor([0], dtype=torch.int64))
    ones = g.op("Expand", one, g.op("Shape", x))
    return g.op("ScatterElements", zeros, x, ones, axis_i=0, reduction_s="add")


def _batch_norm(
    g: Any,
    x: Any,
    weight: Any,
    bias: Any,
    mean: Any,
    var: Any,
    training: Any,
    momentum: Any,
    eps: Any,
    cudnn_enabled: Any,
) -> Any:
    if _const(training):
        raise OpsetError("aten::batch_norm in training mode is not exported (export runs in eval mode)")
    channels = g.op("Shape", mean)
    if weight.node().mustBeNone():
        weight = g.op("ConstantOfShape", channels, value_t=torch.tensor([1.0]))
    if bias.node().mustBeNone():
        bias = g.op("ConstantOfShape", channels, value_t=torch.tensor([0.0]))
    return g.op(
        "BatchNormalization",
        x,
        weight,
        bias,
        mean,
        var,
        epsilon_f=float(_const(eps)),
        momentum_f=1.0 - float(_const(momentum)),
    )


_SYMBOLICS: dict[str, Callable[..., Any]] = {
    "aten::atanh": _atanh,
    "aten::eye": _eye,
    "aten::__iand_": _iand,
    "aten::index_add": _index_add,
    "aten::scatter_reduce": _scatter_reduce,
    "aten::bincount": _bincount,
    "aten::batch_norm": _batch_norm,
}


@contextmanager
def bevtraj_symbolics(opset: int) -> Iterator[None]:
    """Register the translations above for an export at ``opset``, and remove them afterwards.

    They are registered at the export's own opset, so they take precedence over the exporter's
    versions for that opset (a custom symbolic registered at a lower opset would lose to a built-in
    one registered at a higher opset).
    """
    for name, fn in _SYMBOLICS.items():
        torch.onnx.register_custom_op_symbolic(name, fn, opset)
    try:
        yield
    finally:
        for name in _SYMBOLICS:
            torch.onnx.unregister_custom_op_symbolic(name, opset)
