"""ONNX Runtime backend: the raw network exported to ONNX (in memory or from a file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from models.errors import WeightsError
from models.net import RotatedYolo


class OnnxRuntimeBackend:
    """Runs an ONNX model whose input is ``images [B,3,S,S]`` and outputs the three raw levels."""

    name = "onnxruntime"

    def __init__(
        self, model_bytes_or_path: bytes | str | Path, *, device: str = "cpu", threads: int | None = None
    ):
        try:
            import onnxruntime as ort
        except ImportError as err:  # pragma: no cover - onnxruntime is an optional dependency
            raise WeightsError(
                "the onnxruntime backend needs the onnxruntime package (pip install onnxruntime)"
            ) from err
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        options.intra_op_num_threads = threads or torch.get_num_threads()
        options.inter_op_num_threads = 1
        providers = (
            ["CUDAExecutionProvider", "CPUExecutionProvider"]
            if device.startswith("cuda")
            else ["CPUExecutionProvider"]
        )
        source = str(model_bytes_or_path) if isinstance(model_bytes_or_path, Path) else model_bytes_or_path
        try:
            self.session = ort.InferenceSession(source, options, providers=providers)
        except Exception as err:
            raise WeightsError(f"cannot load the ONNX model: {' '.join(str(err).split())[:200]}") from None
        self.input_name = self.session.get_inputs()[0].name

    @staticmethod
    def from_model(model: RotatedYolo, input_size: int, *, device: str = "cpu") -> OnnxRuntimeBackend:
        from models.export import export_onnx_bytes

        return OnnxRuntimeBackend(export_onnx_bytes(model, input_size), device=device)

    def __call__(self, x: torch.Tensor) -> list[torch.Tensor]:
        feed = np.ascontiguousarray(x.detach().cpu().numpy(), dtype=np.float32)
        return [torch.from_numpy(o) for o in self.session.run(None, {self.input_name: feed})]
