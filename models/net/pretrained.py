"""Offline ImageNet initialisation of backbones from files in ``models/pretrained/``.

See ``models/pretrained/PROVENANCE.md`` for where each file comes from.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from models.errors import WeightsError

PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "pretrained"
MOBILENETV2_FILE = PRETRAINED_DIR / "mobilenetv2_imagenet_features.pt"


def load_imagenet_mobilenetv2(backbone: nn.Module, path: Path = MOBILENETV2_FILE) -> None:
    """Copy ImageNet MobileNetV2 weights (keys ``features.N...``) into a ``MobileNetV2Backbone``.

    Every backbone parameter and batch-norm buffer except those of the attention modules must be
    matched by name and shape; attention modules stay randomly initialised.

    Raises:
        WeightsError: the file is missing or does not cover the backbone.
    """
    if not path.is_file():
        raise WeightsError(f"{path}: ImageNet MobileNetV2 weights not found")
    source = torch.load(path, map_location="cpu", weights_only=True)
    own = backbone.state_dict()
    wanted = {k for k in own if ".attn." not in k}
    missing = sorted(k for k in wanted if k not in source)
    wrong = sorted(k for k in wanted if k in source and source[k].shape != own[k].shape)
    if missing or wrong:
        raise WeightsError(
            f"{path}: does not fit the MobileNetV2 backbone ({len(missing)} missing, e.g. {missing[:2]}; "
            f"{len(wrong)} of another shape, e.g. {wrong[:2]})"
        )
    update = {k: source[k].to(own[k].dtype) for k in wanted}
    backbone.load_state_dict(update, strict=False)
