"""The SARM rotated-YOLO network: ``build_model(variant, attention=...)`` and its variants.

Variants (an explicit registry, ``VARIANTS``):

* ``sarm-darknet53`` - the thesis's network: Darknet-53 with SARM resblocks and the YOLOv3
  top-down neck, about 68M parameters, 608 input.
* ``sarm-mobilenetv2`` - the edge variant: MobileNetV2 inverted residuals with attention after each
  block and a light FPN; ImageNet initialisation available offline (``pretrained_backbone=True``).
* ``sarm-nanodet`` - the COCO-pretrained edge variant: NanoDet-g's CSP backbone, PAN and 3x3 head
  convolutions (ported from the teacher's ONNX file, ``models.net.nanodet``), SARM attention per
  level, the rotated YOLO heads; 416 input.
* ``sarm-tiny`` - a small Darknet-style network for tests and quick experiments (256 input).

Attention is one of ``ATTENTIONS`` (``sarm``, ``cbam``, ``se``, ``none``) for the thesis's ablation.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

from models.anchors import anchors_for
from models.net.backbones import DarknetBackbone, MobileNetV2Backbone
from models.net.blocks import ATTENTIONS, CBAM, CBL, SARM, SE, AttentionResBlock
from models.net.nanodet import CspNetG, NanoSarmNeck, init_person_confidence, load_coco_nanodet
from models.net.necks import LightFPN, YoloV3Neck
from models.net.pretrained import load_imagenet_mobilenetv2
from models.net.yolo import RotatedYolo

__all__ = [
    "ATTENTIONS",
    "CBAM",
    "CBL",
    "SARM",
    "SE",
    "VARIANTS",
    "AttentionResBlock",
    "RotatedYolo",
    "VariantSpec",
    "build_model",
]


@dataclass(frozen=True)
class VariantSpec:
    """How to build one variant: ``make(attention) -> (backbone, neck)`` and its nominal input size."""

    make: Callable[[str], tuple[nn.Module, nn.Module]]
    input_size: int
    description: str
    pretrained: Callable[[nn.Module, nn.Module], object] | None = None
    """``pretrained(backbone, neck)`` loads the variant's pretrained weights (offline files); what it
    returns goes to ``init_heads``."""
    init_heads: Callable[[nn.ModuleList, object], None] | None = None
    """``init_heads(heads, pretrained_result)``: pretrained starting values of the rotated heads."""


def _darknet53(attention: str) -> tuple[nn.Module, nn.Module]:
    backbone = DarknetBackbone(attention, (1, 2, 8, 8, 4), width=32)
    return backbone, YoloV3Neck(backbone.channels)


def _mobilenetv2(attention: str) -> tuple[nn.Module, nn.Module]:
    backbone = MobileNetV2Backbone(attention)
    return backbone, LightFPN(backbone.channels, width=96, depth=2)


def _nanodet(attention: str) -> tuple[nn.Module, nn.Module]:
    backbone = CspNetG()
    return backbone, NanoSarmNeck(attention, backbone.channels)


def _imagenet_mobilenetv2(backbone: nn.Module, neck: nn.Module) -> None:
    load_imagenet_mobilenetv2(backbone)


def _tiny(attention: str) -> tuple[nn.Module, nn.Module]:
    backbone = DarknetBackbone(attention, (1, 1, 1, 1, 1), width=8)
    return backbone, LightFPN(backbone.channels, width=48, depth=1)


VARIANTS: dict[str, VariantSpec] = {
    "sarm-darknet53": VariantSpec(_darknet53, 608, "thesis size class: Darknet-53 + SARM, YOLOv3 neck"),
    "sarm-mobilenetv2": VariantSpec(
        _mobilenetv2, 608, "edge: MobileNetV2 + attention, light FPN", pretrained=_imagenet_mobilenetv2
    ),
    "sarm-nanodet": VariantSpec(
        _nanodet,
        416,
        "edge, COCO-pretrained: NanoDet-g's CSP backbone, PAN and head convs + SARM per level",
        pretrained=load_coco_nanodet,
        init_heads=init_person_confidence,  # type: ignore[arg-type]
    ),
    "sarm-tiny": VariantSpec(_tiny, 256, "tiny Darknet-style network for tests"),
}


def build_model(
    variant: str = "sarm-mobilenetv2",
    *,
    attention: str = "sarm",
    pretrained_backbone: bool = False,
    anchors: torch.Tensor | None = None,
    input_size: int | None = None,
) -> RotatedYolo:
    """Build a ``RotatedYolo`` of the named variant with randomly initialised weights.

    Args:
        variant: a key of ``VARIANTS``.
        attention: one of ``ATTENTIONS``.
        pretrained_backbone: load pretrained weights (only variants that have them, read from the
            project's files, never downloaded): ImageNet for ``sarm-mobilenetv2``'s backbone, COCO
            for ``sarm-nanodet``'s backbone and neck.
        anchors: ``[3, A, 2]`` anchor ``(w, h)`` in input pixels; default ``anchors_for(input_size)``.
        input_size: nominal input size (a multiple of 32); default the variant's.

    Raises:
        ValueError: unknown variant or attention, or no pretrained weights for the variant.
    """
    spec = VARIANTS.get(variant)
    if spec is None:
        raise ValueError(f"unknown variant {variant!r}; expected one of {', '.join(VARIANTS)}")
    if attention not in ATTENTIONS:
        raise ValueError(f"unknown attention {attention!r}; expected one of {', '.join(ATTENTIONS)}")
    size = input_size or spec.input_size
    if size % 32:
        raise ValueError(f"input_size must be a multiple of 32, got {size}")
    backbone, neck = spec.make(attention)
    loaded: object = None
    if pretrained_backbone:
        if spec.pretrained is None:
            raise ValueError(f"variant {variant!r} has no pretrained backbone")
        loaded = spec.pretrained(backbone, neck)
    model = RotatedYolo(
        backbone,
        neck,
        anchors if anchors is not None else anchors_for(size),
        variant=variant,
        attention=attention,
        input_size=size,
    )
    if pretrained_backbone and spec.init_heads is not None:
        spec.init_heads(model.heads, loaded)
    return model
