"""``RotatedYolo``: backbone -> top-down FPN -> one rotated-box head per level (thesis eq. 1)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from models.net.necks import RotatedHead


class RotatedYolo(nn.Module):
    """The SARM rotated-YOLO people detector.

    Eval and train contract: ``forward(x)`` takes ``[B, 3, S, S]`` float32 RGB in ``[0, 1]`` (``S`` a
    multiple of 32; letterboxed with ``models.preprocess.letterbox``) and returns the raw outputs, a
    list of three tensors ``[B, A, S/s, S/s, 6]`` for strides ``s = 8, 16, 32`` (P1 small, P2 medium,
    P3 large people) holding ``(tx, ty, tw, th, t_angle, t_conf)`` per anchor and cell. Decode with
    ``models.decode.decode_outputs(raw, model.anchors, model.strides)``; train with
    ``models.loss.RotatedYoloLoss(model.anchors, model.strides)``. The same in both modes.

    Attributes:
        anchors: ``[3, A, 2]`` buffer, anchor ``(w, h)`` in input pixels.
        strides: ``(8, 16, 32)``.
        variant, attention: the names it was built from (``models.net.build_model``).
        input_size: nominal (training) input size in pixels.
    """

    anchors: Tensor

    def __init__(
        self,
        backbone: nn.Module,
        neck: nn.Module,
        anchors: Tensor,
        *,
        variant: str,
        attention: str,
        input_size: int,
        strides: tuple[int, int, int] = (8, 16, 32),
    ) -> None:
        super().__init__()
        if anchors.ndim != 3 or anchors.shape[0] != 3 or anchors.shape[2] != 2:
            raise ValueError(f"anchors must be [3, A, 2], got {list(anchors.shape)}")
        self.backbone = backbone
        self.neck = neck
        n_anchors = anchors.shape[1]
        channels: tuple[int, int, int] = neck.channels  # type: ignore[assignment]
        self.heads = nn.ModuleList([RotatedHead(c, n_anchors) for c in channels])
        self.register_buffer("anchors", anchors.detach().clone().float())
        self.strides = strides
        self.variant = variant
        self.attention = attention
        self.input_size = input_size
        self.frozen_blocks = 0

    def blocks(self) -> list[nn.Module]:
        """The freezable blocks, input side first: the backbone's, then the neck's pretrained parts
        (``neck.pretrained_blocks()``, where the neck has them)."""
        extra: list[nn.Module] = getattr(self.neck, "pretrained_blocks", list)()
        return [*self.backbone.blocks(), *extra]  # type: ignore[operator]

    def freeze_leading_blocks(self, n: int) -> None:
        """Keep the first ``n`` blocks (``blocks()``) fixed while training (Detectron's "freeze at").

        Their parameters stop taking gradients and their batch norms stay in eval mode (running
        statistics, not the batch's), so no backward pass runs through the high-resolution stem: on a
        CPU this halves a MobileNetV2 training step when ``n`` covers strides 2 and 4 (``n = 4``).
        ``n = 0`` trains everything.

        Raises:
            ValueError: ``n`` is negative or more than the model has.
        """
        blocks = self.blocks()
        if not 0 <= n <= len(blocks):
            raise ValueError(f"can freeze 0..{len(blocks)} blocks, not {n}")
        for i, block in enumerate(blocks):
            for p in block.parameters():
                p.requires_grad_(i >= n)
        self.frozen_blocks = n
        self.train(self.training)

    def train(self, mode: bool = True) -> RotatedYolo:
        super().train(mode)
        for block in self.blocks()[: self.frozen_blocks]:
            block.eval()
        return self

    def forward(self, x: Tensor) -> list[Tensor]:
        if self.training and self.frozen_blocks >= len(self.backbone.blocks()):  # type: ignore[operator]
            with torch.no_grad():  # a wholly frozen backbone needs no autograd graph
                c = self.backbone(x)
            feats = self.neck(c)
        else:
            feats = self.neck(self.backbone(x))
        return [head(p) for head, p in zip(self.heads, feats, strict=True)]

    def num_parameters(self) -> int:
        """Number of trainable parameters."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)

    def extra_repr(self) -> str:
        return f"variant={self.variant!r}, attention={self.attention!r}, input_size={self.input_size}"
