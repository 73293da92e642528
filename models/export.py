"""Export the raw network to ONNX or TorchScript, with the weights' metadata embedded.

The exported graph is ``RotatedYolo.forward``: input ``images [B, 3, S, S]`` float32 RGB in ``[0, 1]``
(batch dynamic, ``S`` fixed at export), outputs ``p1, p2, p3`` ``[B, A, S/s, S/s, 6]`` for strides
8, 16, 32. Decoding, the confidence threshold and ONMS run after it (``models.detector``), so an
exported model gives the same detections as the PyTorch one. The ``WeightsMeta`` travels as JSON: in
ONNX ``metadata_props["fisheye_occupancy_meta"]``, in TorchScript the extra file ``meta.json``.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.util
import io
import json
import os
import tempfile
import warnings
from pathlib import Path

import torch
from torch import Tensor, nn

from models.errors import WeightsError
from models.weights import WeightsMeta

META_KEY = "fisheye_occupancy_meta"
OUTPUT_NAMES = ("p1", "p2", "p3")
FORMATS = ("onnx", "torchscript")


def _need_onnx() -> None:
    """``WeightsError`` naming the extra to install when the ``onnx`` package is missing."""
    if importlib.util.find_spec("onnx") is None:
        raise WeightsError(
            "ONNX export and .onnx weights need the onnx package: pip install 'fisheye-occupancy[onnx]'"
        )


class _TupleOutputs(nn.Module):
    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: Tensor) -> tuple[Tensor, ...]:
        return tuple(self.model(x))


def _prepared(model: nn.Module) -> nn.Module:
    return _TupleOutputs(copy.deepcopy(model).cpu().float().eval())


def export_onnx_bytes(
    model: nn.Module, input_size: int, *, meta: WeightsMeta | None = None, opset: int = 17
) -> bytes:
    """The ONNX model (bytes) of ``model`` at a ``input_size`` square input, batch dynamic."""
    if input_size % 32:
        raise ValueError(f"input_size must be a multiple of 32, got {input_size}")
    _need_onnx()  # torch's exporter needs it too
    example = torch.zeros(1, 3, input_size, input_size)
    buffer = io.BytesIO()
    axes = {name: {0: "batch"} for name in ("images", *OUTPUT_NAMES)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice; dynamo needs onnxscript
        torch.onnx.export(
            _prepared(model),
            (example,),
            buffer,  # type: ignore[arg-type]
            dynamo=False,
            input_names=["images"],
            output_names=list(OUTPUT_NAMES),
            dynamic_axes=axes,
            opset_version=opset,
            do_constant_folding=True,
        )
    data = buffer.getvalue()
    if meta is None:
        return data
    import onnx

    proto = onnx.load_from_string(data)
    entry = proto.metadata_props.add()
    entry.key, entry.value = META_KEY, json.dumps(dataclasses.asdict(meta))
    return bytes(proto.SerializeToString())


def export_torchscript_bytes(model: nn.Module, input_size: int, *, meta: WeightsMeta | None = None) -> bytes:
    """The traced TorchScript module (bytes) of ``model`` at a ``input_size`` square input."""
    example = torch.zeros(1, 3, input_size, input_size)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traced = torch.jit.trace(_prepared(model), example)
    buffer = io.BytesIO()
    extra = {"meta.json": json.dumps(dataclasses.asdict(meta))} if meta is not None else {}
    torch.jit.save(traced, buffer, _extra_files=extra)
    return buffer.getvalue()


def export_model(
    model: nn.Module, path: str | Path, fmt: str, input_size: int, *, meta: WeightsMeta | None = None
) -> Path:
    """Write ``model`` exported as ``fmt`` (``onnx`` or ``torchscript``) to ``path`` atomically."""
    if fmt == "onnx":
        data = export_onnx_bytes(model, input_size, meta=meta)
    elif fmt == "torchscript":
        data = export_torchscript_bytes(model, input_size, meta=meta)
    else:
        raise ValueError(f"unknown export format {fmt!r}; expected one of {', '.join(FORMATS)}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)
    return path


def read_onnx_meta(path: str | Path) -> WeightsMeta:
    """The ``WeightsMeta`` embedded in an exported ONNX file (``WeightsError`` if none or unreadable)."""
    _need_onnx()
    import onnx

    try:
        proto = onnx.load(str(path), load_external_data=False)
    except Exception as err:
        raise WeightsError(f"{path}: not a readable ONNX file: {' '.join(str(err).split())[:200]}") from None
    props = {p.key: p.value for p in proto.metadata_props}
    if META_KEY not in props:
        raise WeightsError(
            f"{path}: ONNX file without fisheye-occupancy metadata (export it with `occupancy export`)"
        )
    try:
        data = json.loads(props[META_KEY])
    except json.JSONDecodeError:
        raise WeightsError(f"{path}: corrupt metadata in the ONNX file") from None
    return WeightsMeta.from_dict(str(path), data)


def onnx_input_size(path: str | Path) -> int:
    """The fixed square input size of an exported ONNX model."""
    _need_onnx()
    import onnx

    proto = onnx.load(str(path), load_external_data=False)
    dims = proto.graph.input[0].type.tensor_type.shape.dim
    return int(dims[2].dim_value)
