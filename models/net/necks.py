"""Top-down feature fusion (FPN with lateral connections) and the per-level prediction heads.

A neck maps ``(C1, C2, C3)`` (strides 8, 16, 32) to ``(P1, P2, P3)`` at the same strides, where
``P1, P2, P3`` detect small, medium and large people; ``channels`` gives their channel counts.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from models.net.blocks import CBL


def _upsample(x: Tensor) -> Tensor:
    return F.interpolate(x, scale_factor=2.0, mode="nearest")


class YoloV3Neck(nn.Module):
    """YOLOv3's top-down path: five alternating 1x1/3x3 CBL units per level, a 1x1 CBL and 2x
    upsampling into the next finer level, concatenated with its lateral ``C_k``; then a 3x3 CBL per
    level. With Darknet-53 channels ``(256, 512, 1024)`` this is the RAPiD/YOLOv3 neck.
    """

    def __init__(self, c_in: tuple[int, int, int]) -> None:
        super().__init__()
        c1, c2, c3 = c_in

        def five(c_i: int, c: int) -> nn.Sequential:
            return nn.Sequential(
                CBL(c_i, c, 1), CBL(c, 2 * c, 3), CBL(2 * c, c, 1), CBL(c, 2 * c, 3), CBL(2 * c, c, 1)
            )

        self.set3 = five(c3, c3 // 2)
        self.out3 = CBL(c3 // 2, c3, 3)
        self.lat3 = CBL(c3 // 2, c2 // 2, 1)
        self.set2 = five(c2 + c2 // 2, c2 // 2)
        self.out2 = CBL(c2 // 2, c2, 3)
        self.lat2 = CBL(c2 // 2, c1 // 2, 1)
        self.set1 = five(c1 + c1 // 2, c1 // 2)
        self.out1 = CBL(c1 // 2, c1, 3)
        self.channels = (c1, c2, c3)

    def forward(self, feats: tuple[Tensor, Tensor, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        c1, c2, c3 = feats
        x3 = self.set3(c3)
        x2 = self.set2(torch.cat([_upsample(self.lat3(x3)), c2], dim=1))
        x1 = self.set1(torch.cat([_upsample(self.lat2(x2)), c1], dim=1))
        return self.out1(x1), self.out2(x2), self.out3(x3)


class LightFPN(nn.Module):
    """A light FPN for edge backbones: 1x1 CBL laterals to ``width`` channels, top-down 2x nearest
    upsampling added into the finer level, then ``depth`` depthwise-separable 3x3 CBL pairs per level.
    """

    def __init__(self, c_in: tuple[int, int, int], width: int = 96, depth: int = 2) -> None:
        super().__init__()
        self.lateral = nn.ModuleList([CBL(c, width, 1) for c in c_in])

        def smooth() -> nn.Sequential:
            layers: list[nn.Module] = []
            for _ in range(depth):
                layers += [CBL(width, width, 3, groups=width), CBL(width, width, 1)]
            return nn.Sequential(*layers)

        self.smooth = nn.ModuleList([smooth() for _ in c_in])
        self.channels = (width, width, width)

    def forward(self, feats: tuple[Tensor, Tensor, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        l1, l2, l3 = (lat(f) for lat, f in zip(self.lateral, feats, strict=True))
        t3 = l3
        t2 = l2 + _upsample(t3)
        t1 = l1 + _upsample(t2)
        return self.smooth[0](t1), self.smooth[1](t2), self.smooth[2](t3)


class RotatedHead(nn.Module):
    """One level's prediction: a 1x1 convolution ``[B, C, H, W] -> [B, A, H, W, 6]``.

    The six numbers per anchor and cell are ``(tx, ty, tw, th, t_angle, t_conf)`` (raw, before the
    sigmoid/exp of ``models.decode``). The confidence bias starts at ``logit(prior)`` so that training
    starts with few false positives.
    """

    def __init__(self, c_in: int, n_anchors: int, prior: float = 0.01) -> None:
        super().__init__()
        self.n_anchors = n_anchors
        self.conv = nn.Conv2d(c_in, n_anchors * 6, 1, bias=True)
        with torch.no_grad():
            assert self.conv.bias is not None
            bias = self.conv.bias.view(n_anchors, 6)
            bias.zero_()
            bias[:, 5] = float(torch.logit(torch.tensor(prior)))

    def forward(self, x: Tensor) -> Tensor:
        b, _, h, w = x.shape
        return self.conv(x).view(b, self.n_anchors, 6, h, w).permute(0, 1, 3, 4, 2)
