"""Backbones: ``[B, 3, S, S]`` images -> three feature maps ``(C1, C2, C3)`` at strides 8, 16, 32.

Each backbone has ``channels: tuple[int, int, int]``, the channel counts of ``C1, C2, C3``.
"""

from __future__ import annotations

from torch import Tensor, nn

from models.net.blocks import CBL, AttentionResBlock, make_attention


class DarknetBackbone(nn.Module):
    """Darknet-53 (YOLOv3) with attention resblocks (the thesis's SARM resblocks).

    ``stage_blocks=(1, 2, 8, 8, 4)`` and ``width=32`` give Darknet-53; smaller values give the tiny
    test variant. Each stage is a stride-2 3x3 CBL followed by its resblocks.
    """

    def __init__(
        self, attention: str, stage_blocks: tuple[int, ...] = (1, 2, 8, 8, 4), width: int = 32
    ) -> None:
        super().__init__()
        if len(stage_blocks) != 5:
            raise ValueError("a Darknet backbone has 5 stages (strides 2, 4, 8, 16, 32)")
        self.stem = CBL(3, width, 3)
        stages: list[nn.Module] = []
        c_in = width
        for i, n in enumerate(stage_blocks):
            c_out = width * 2 ** (i + 1)
            stages.append(
                nn.Sequential(
                    CBL(c_in, c_out, 3, stride=2), *[AttentionResBlock(c_out, attention) for _ in range(n)]
                )
            )
            c_in = c_out
        self.stages = nn.ModuleList(stages)
        self.channels = (width * 8, width * 16, width * 32)

    def blocks(self) -> list[nn.Module]:
        """The backbone's blocks in input-to-output order (the stem, then the five stages)."""
        return [self.stem, *self.stages]

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        x = self.stem(x)
        x = self.stages[1](self.stages[0](x))
        c1 = self.stages[2](x)
        c2 = self.stages[3](c1)
        c3 = self.stages[4](c2)
        return c1, c2, c3


class InvertedResidual(nn.Module):
    """MobileNetV2 inverted residual with attention: ``y = A(conv(x))``, plus ``x`` when shapes match.

    ``conv`` is (1x1 expand, BN, ReLU6,) 3x3 depthwise, BN, ReLU6, 1x1 project, BN - laid out as in
    torchvision's MobileNetV2 so that ImageNet weights (``features.N.conv.K``) load by name.
    """

    def __init__(self, c_in: int, c_out: int, stride: int, expand: int, attention: str) -> None:
        super().__init__()
        hidden = c_in * expand
        layers: list[nn.Module] = []
        if expand != 1:
            layers += [nn.Conv2d(c_in, hidden, 1, bias=False), nn.BatchNorm2d(hidden), nn.ReLU6(inplace=True)]
        layers += [
            nn.Conv2d(hidden, hidden, 3, stride, 1, groups=hidden, bias=False),
            nn.BatchNorm2d(hidden),
            nn.ReLU6(inplace=True),
            nn.Conv2d(hidden, c_out, 1, bias=False),
            nn.BatchNorm2d(c_out),
        ]
        self.conv = nn.Sequential(*layers)
        self.attn = make_attention(attention, c_out)
        self.residual = stride == 1 and c_in == c_out

    def forward(self, x: Tensor) -> Tensor:
        y = self.attn(self.conv(x))
        return x + y if self.residual else y


# (expansion t, channels c, repeats n, first stride s) of MobileNetV2 (Sandler et al. 2018), width 1.0
_MOBILENETV2_SETTINGS: tuple[tuple[int, int, int, int], ...] = (
    (1, 16, 1, 1),
    (6, 24, 2, 2),
    (6, 32, 3, 2),
    (6, 64, 4, 2),
    (6, 96, 3, 1),
    (6, 160, 3, 2),
    (6, 320, 1, 1),
)
# indices into ``features`` whose outputs are C1 (stride 8), C2 (stride 16), C3 (stride 32)
_MOBILENETV2_TAPS = (6, 13, 17)


class MobileNetV2Backbone(nn.Module):
    """MobileNetV2 (width 1.0, features 0..17; the 1280-channel classifier conv is left out).

    Attention follows every inverted residual block. ``features`` keeps torchvision's numbering so
    ``load_imagenet`` maps ``features.N.*`` keys one to one. ``C1, C2, C3`` have 32, 96, 320 channels.
    """

    def __init__(self, attention: str) -> None:
        super().__init__()
        layers: list[nn.Module] = [
            nn.Sequential(nn.Conv2d(3, 32, 3, 2, 1, bias=False), nn.BatchNorm2d(32), nn.ReLU6(inplace=True))
        ]
        c_in = 32
        for t, c, n, s in _MOBILENETV2_SETTINGS:
            for i in range(n):
                layers.append(InvertedResidual(c_in, c, s if i == 0 else 1, t, attention))
                c_in = c
        self.features = nn.Sequential(*layers)
        self.channels = (32, 96, 320)

    def blocks(self) -> list[nn.Module]:
        """The backbone's blocks in input-to-output order (``features[0]`` is the stride-2 stem)."""
        return list(self.features)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        taps: list[Tensor] = []
        for i, layer in enumerate(self.features):
            x = layer(x)
            if i in _MOBILENETV2_TAPS:
                taps.append(x)
        return taps[0], taps[1], taps[2]
