"""Inference backends: run the raw network on a ``[B, 3, S, S]`` float32 batch.

A backend is a callable ``backend(x: Tensor[B,3,S,S]) -> list[Tensor[B, A, H_k, W_k, 6]]`` (the raw
outputs of ``RotatedYolo``), built once by its factory from a model and the input size. Decoding and
ONMS are the same for every backend (``models.detector``). The list is explicit and ordered.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import torch

from models.net import RotatedYolo


class Backend(Protocol):
    name: str

    def __call__(self, x: torch.Tensor) -> list[torch.Tensor]: ...


def _torch(model: RotatedYolo, input_size: int, device: str) -> Backend:
    from models.backends.torch_backend import TorchBackend

    return TorchBackend(model, device=device)


def _onnxruntime(model: RotatedYolo, input_size: int, device: str) -> Backend:
    from models.backends.onnxruntime_backend import OnnxRuntimeBackend

    return OnnxRuntimeBackend.from_model(model, input_size, device=device)


BACKENDS: dict[str, Callable[[RotatedYolo, int, str], Backend]] = {
    "torch": _torch,
    "onnxruntime": _onnxruntime,
}


def make_backend(name: str, model: RotatedYolo, input_size: int, device: str = "cpu") -> Backend:
    """The backend called ``name`` (a key of ``BACKENDS``) running ``model`` at ``input_size``."""
    factory = BACKENDS.get(name)
    if factory is None:
        raise ValueError(f"unknown backend {name!r}; expected one of {', '.join(BACKENDS)}")
    return factory(model, input_size, device)
