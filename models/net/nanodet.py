"""NanoDet-g's COCO-trained network in torch, as backbone and neck of the ``sarm-nanodet`` variant.

The teacher's ONNX file (``models/teacher/weights``) holds NanoDet-g (RangiLyu/nanodet, Apache-2.0):
a CSP backbone (``CspNetG``: a stride-2 convolution, max pooling, four CSP blocks of tiny residual
blocks joined by concatenation; batch norm folded into the convolutions, LeakyReLU 0.1), a PAN neck
(1x1 lateral convolutions, bilinear top-down and bottom-up sums, 128 channels at strides 8, 16, 32)
and a head of one 3x3 convolution per level before its class/box convolution. This module writes that
network as torch modules and ports the weights from the ONNX file (``load_nanodet_weights``); the
ported network's outputs equal the ONNX model's (tested). ``NanoDetG`` is the whole COCO detector;
``sarm-nanodet`` (``models.net``) keeps its backbone, PAN and 3x3 head convolutions and puts the
thesis's SARM attention and the rotated YOLO heads on top.

Input contract (as every ``RotatedYolo``): ``[B, 3, S, S]`` float32 RGB in ``[0, 1]``;
``BgrNormalise`` turns it into what NanoDet was trained on (BGR, 0-255, NanoDet's mean and std).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from models.errors import WeightsError

MEAN_BGR = (103.53, 116.28, 123.675)
STD_BGR = (57.375, 57.12, 58.395)
PAN_CHANNELS = 128


class ConvAct(nn.Module):
    """Convolution with bias (batch norm folded in) and LeakyReLU 0.1: ``[B, c_in, H, W] -> [B, c_out, H/s, W/s]``."""

    def __init__(self, c_in: int, c_out: int, kernel: int = 3, stride: int = 1, act: bool = True) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, kernel, stride, kernel // 2, bias=True)
        self.act = nn.LeakyReLU(0.1, inplace=True) if act else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        return self.act(self.conv(x))


class BgrNormalise(nn.Module):
    """RGB in ``[0, 1]`` -> NanoDet's input: BGR, ``(255 x - mean) / std`` per channel. Shape kept."""

    mean: Tensor
    inv_std: Tensor

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor(MEAN_BGR).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("inv_std", 1.0 / torch.tensor(STD_BGR).view(1, 3, 1, 1), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        return (x.flip(1) * 255.0 - self.mean) * self.inv_std


class TinyResBlock(nn.Module):
    """``c -> c/2 -> c/2``, concatenated: ``[B, c, H, W] -> [B, c, H, W]``."""

    def __init__(self, c: int) -> None:
        super().__init__()
        self.in_conv = ConvAct(c, c // 2)
        self.mid_conv = ConvAct(c // 2, c // 2)

    def forward(self, x: Tensor) -> Tensor:
        x = self.in_conv(x)
        return torch.cat([self.mid_conv(x), x], dim=1)


class CspBlock(nn.Module):
    """``in_conv`` (stride ``s``), tiny residual blocks, ``res_out_conv``, concatenated with the
    ``in_conv`` output: ``[B, c, H, W] -> [B, 2c, H/s, W/s]``."""

    def __init__(self, c: int, blocks: int, stride: int) -> None:
        super().__init__()
        self.in_conv = ConvAct(c, c, 3, stride)
        self.res_blocks = nn.Sequential(*[TinyResBlock(c) for _ in range(blocks)])
        self.res_out_conv = ConvAct(c, c)

    def forward(self, x: Tensor) -> Tensor:
        x = self.in_conv(x)
        return torch.cat([self.res_out_conv(self.res_blocks(x)), x], dim=1)


class CspNetG(nn.Module):
    """NanoDet-g's backbone: ``[B, 3, S, S]`` RGB in ``[0, 1]`` -> ``C3, C4, C5`` with 128, 256, 512
    channels at strides 8, 16, 32."""

    def __init__(self) -> None:
        super().__init__()
        self.normalise = BgrNormalise()
        self.stem = ConvAct(3, 32, 3, 2)
        self.pool = nn.MaxPool2d(3, 2, 1)
        self.stage1 = CspBlock(32, 1, 1)  # stride 4, 64 out
        self.stage2 = CspBlock(64, 2, 2)  # stride 8, 128 out
        self.stage3 = CspBlock(128, 2, 2)  # stride 16, 256 out
        self.stage4 = CspBlock(256, 3, 2)  # stride 32, 512 out
        self.channels = (128, 256, 512)

    def blocks(self) -> list[nn.Module]:
        """Input-to-output order, for ``RotatedYolo.freeze_leading_blocks`` (6 freezes them all)."""
        return [self.stem, self.pool, self.stage1, self.stage2, self.stage3, self.stage4]

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        x = self.stage1(self.pool(self.stem(self.normalise(x))))
        c3 = self.stage2(x)
        c4 = self.stage3(c3)
        return c3, c4, self.stage4(c4)


class NanoPAN(nn.Module):
    """NanoDet's PAN: lateral 1x1 convolutions to 128 channels, bilinear top-down then bottom-up sums.

    ``(C3, C4, C5) -> (P3, P4, P5)``, each ``[B, 128, S/s, S/s]``.
    """

    def __init__(self, c_in: tuple[int, int, int] = (128, 256, 512)) -> None:
        super().__init__()
        self.lateral = nn.ModuleList([nn.Conv2d(c, PAN_CHANNELS, 1) for c in c_in])
        self.channels = (PAN_CHANNELS, PAN_CHANNELS, PAN_CHANNELS)

    def forward(self, feats: tuple[Tensor, Tensor, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        l3, l4, l5 = (conv(f) for conv, f in zip(self.lateral, feats, strict=True))
        t4 = l4 + F.interpolate(l5, scale_factor=2.0, mode="bilinear", align_corners=False)
        p3 = l3 + F.interpolate(t4, scale_factor=2.0, mode="bilinear", align_corners=False)
        p4 = t4 + F.interpolate(p3, scale_factor=0.5, mode="bilinear", align_corners=False)
        p5 = l5 + F.interpolate(p4, scale_factor=0.5, mode="bilinear", align_corners=False)
        return p3, p4, p5


class NanoDetG(nn.Module):
    """The whole COCO detector: ``[B, 3, 416, 416]`` RGB in ``[0, 1]`` -> three ``[B, 124, S/s, S/s]``
    head outputs (80 class logits, 4 x 11 distance bins), equal to the teacher's ONNX outputs."""

    def __init__(self) -> None:
        super().__init__()
        self.backbone = CspNetG()
        self.pan = NanoPAN(self.backbone.channels)
        self.head_convs = nn.ModuleList([ConvAct(PAN_CHANNELS, PAN_CHANNELS) for _ in range(3)])
        self.head_out = nn.ModuleList([nn.Conv2d(PAN_CHANNELS, 124, 1) for _ in range(3)])

    def forward(self, x: Tensor) -> list[Tensor]:
        feats = self.pan(self.backbone(x))
        return [out(conv(p)) for conv, out, p in zip(self.head_convs, self.head_out, feats, strict=True)]

    def convs_in_file_order(self) -> list[nn.Conv2d]:
        """Every convolution in the order the ONNX graph holds them (levels from stride 32 down)."""
        backbone = [m for m in self.backbone.modules() if isinstance(m, nn.Conv2d)]
        lateral = list(reversed(list(self.pan.lateral)))
        head: list[nn.Conv2d] = []
        for level in (2, 1, 0):
            head += [self.head_convs[level].conv, self.head_out[level]]  # type: ignore[list-item]
        return [*backbone, *lateral, *head]  # type: ignore[list-item]


def load_nanodet_weights(model: NanoDetG, path: Path | None = None) -> None:
    """Copy the teacher's ONNX weights into ``model`` (every convolution, in file order).

    Needs the ``onnx`` package (``pip install 'fisheye-occupancy[onnx]'``); only building a model
    from COCO weights needs it, not running one. Raises ``WeightsError`` when a shape does not fit.
    """
    try:
        import onnx
        from onnx import numpy_helper
    except ImportError as err:  # pragma: no cover - onnx is in the [onnx] and [test] extras
        raise WeightsError("porting the COCO weights needs the onnx package (pip install onnx)") from err
    from models.teacher.nanodet import NANODET_FILE

    graph = onnx.load(str(path or NANODET_FILE)).graph
    inits = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    cast_of = {n.output[0]: n.input[0] for n in graph.node if n.op_type == "Cast" and n.input[0] in inits}

    def tensor(name: str) -> Tensor:
        return torch.from_numpy(inits[cast_of.get(name, name)].astype("float32"))

    convs = [n for n in graph.node if n.op_type == "Conv"]
    targets = model.convs_in_file_order()
    if len(convs) != len(targets):
        raise WeightsError(f"the ONNX file has {len(convs)} convolutions, the torch network {len(targets)}")
    with torch.no_grad():
        for node, conv in zip(convs, targets, strict=True):
            weight, bias = tensor(node.input[1]), tensor(node.input[2])
            if weight.shape != conv.weight.shape or conv.bias is None or bias.shape != conv.bias.shape:
                raise WeightsError(f"{node.name}: ONNX weight {list(weight.shape)} does not fit {conv}")
            conv.weight.copy_(weight)
            conv.bias.copy_(bias)


class NanoSarmNeck(nn.Module):
    """``sarm-nanodet``'s neck: NanoDet's PAN and 3x3 head convolutions (COCO-trained), then the
    thesis's attention per level. ``(C3, C4, C5) -> three [B, 128, S/s, S/s]``.

    SARM starts close to the identity (``x * sigmoid(~4.6) = 0.99 x``: zero branch weights, channel
    bias 4.6) so the pretrained features reach the new heads unchanged until training moves it.
    """

    def __init__(self, attention: str, c_in: tuple[int, int, int] = (128, 256, 512)) -> None:
        super().__init__()
        from models.net.blocks import SARM, make_attention

        self.pan = NanoPAN(c_in)
        self.head_convs = nn.ModuleList([ConvAct(PAN_CHANNELS, PAN_CHANNELS) for _ in range(3)])
        self.attention = nn.ModuleList([make_attention(attention, PAN_CHANNELS) for _ in range(3)])
        for module in self.attention:
            if isinstance(module, SARM):
                with torch.no_grad():
                    for conv in (module.spatial, module.channel):
                        conv.weight.zero_()
                        assert conv.bias is not None
                        conv.bias.zero_()
                    module.channel.bias.fill_(4.6)  # type: ignore[union-attr]
        self.channels = (PAN_CHANNELS, PAN_CHANNELS, PAN_CHANNELS)

    def pretrained_blocks(self) -> list[nn.Module]:
        """The COCO-trained parts, input side first (``RotatedYolo.freeze_leading_blocks`` goes on
        from the backbone's blocks into these)."""
        return [self.pan, self.head_convs]

    def forward(self, feats: tuple[Tensor, Tensor, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        p3, p4, p5 = self.pan(feats)
        out = [
            att(conv(p)) for att, conv, p in zip(self.attention, self.head_convs, (p3, p4, p5), strict=True)
        ]
        return out[0], out[1], out[2]


def load_coco_nanodet(backbone: nn.Module, neck: nn.Module, path: Path | None = None) -> NanoDetG:
    """COCO weights (ported from the teacher's ONNX file) into ``sarm-nanodet``'s backbone and neck;
    returns the whole ported detector (``init_person_confidence`` takes its person classifier)."""
    if not isinstance(backbone, CspNetG) or not isinstance(neck, NanoSarmNeck):
        raise WeightsError("COCO NanoDet weights fit only sarm-nanodet's backbone and neck")
    full = NanoDetG()
    load_nanodet_weights(full, path)
    backbone.load_state_dict(full.backbone.state_dict())
    neck.pan.load_state_dict(full.pan.state_dict())
    neck.head_convs.load_state_dict(full.head_convs.state_dict())
    return full


PERSON = 0


def init_person_confidence(heads: nn.ModuleList, coco: NanoDetG) -> None:
    """Start every anchor's confidence as NanoDet's COCO person classifier at that level.

    Each rotated head is a 1x1 convolution over the same 128 features NanoDet's class convolution
    reads; copying the person row into the ``t_conf`` outputs makes the untrained detector already
    score real people (and not chairs) where COCO taught it to. Boxes and angles start from zero.
    """
    from models.net.necks import RotatedHead

    with torch.no_grad():
        for head, out in zip(heads, coco.head_out, strict=True):
            assert isinstance(head, RotatedHead) and isinstance(out, nn.Conv2d)
            assert head.conv.bias is not None and out.bias is not None
            a = head.n_anchors
            weight = head.conv.weight.view(a, 6, *head.conv.weight.shape[1:])
            bias = head.conv.bias.view(a, 6)
            weight[:, 5] = out.weight[PERSON]
            bias[:, 5] = out.bias[PERSON]
