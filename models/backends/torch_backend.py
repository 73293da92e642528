"""PyTorch eager backend: batch norm folded, channels-last memory, ``torch.inference_mode``."""

from __future__ import annotations

import torch

from models.net import RotatedYolo
from models.net.fuse import fuse_conv_bn


class TorchBackend:
    """Runs a (fused, eval-mode, channels-last) copy of ``model``; the original is left untouched."""

    name = "torch"

    def __init__(self, model: RotatedYolo, *, device: str = "cpu") -> None:
        self.device = torch.device(device)
        self.model = fuse_conv_bn(model).to(self.device)
        self.model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]

    def __call__(self, x: torch.Tensor) -> list[torch.Tensor]:
        with torch.inference_mode():
            x = x.to(self.device, non_blocking=True).contiguous(memory_format=torch.channels_last)
            return list(self.model(x))
