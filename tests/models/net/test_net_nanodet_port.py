"""``sarm-nanodet``: the COCO NanoDet-g network ported into torch equals the teacher's ONNX model."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from models.net import build_model
from models.net.nanodet import NanoDetG, load_nanodet_weights
from models.teacher.nanodet import NanoDet

ASTRONAUT = Path(__file__).resolve().parents[1] / "teacher" / "data" / "astronaut.jpg"


@pytest.fixture(scope="module")
def ported() -> NanoDetG:
    model = NanoDetG().eval()
    load_nanodet_weights(model)
    return model


def _rgb01(image_bgr: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(image_bgr[:, :, ::-1].copy()).permute(2, 0, 1)[None].float() / 255.0


def test_ported_network_gives_the_onnx_models_outputs_on_a_photo(ported: NanoDetG) -> None:
    image = cv2.imread(str(ASTRONAUT))
    with torch.inference_mode():
        ours = ported(_rgb01(image))
    theirs = NanoDet(threads=1).raw(image[None])
    for a, b in zip(ours, theirs, strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a.numpy(), b, atol=1e-4 * float(np.abs(b).max()))


def test_sarm_nanodet_carries_the_coco_features_into_its_heads(ported: NanoDetG) -> None:
    model = build_model("sarm-nanodet", pretrained_backbone=True).eval()
    image = torch.rand(1, 3, 416, 416)
    with torch.inference_mode():
        feats = model.neck(model.backbone(image))
        pan = ported.pan(ported.backbone(image))
        coco = [conv(p) for conv, p in zip(ported.head_convs, pan, strict=True)]
    for f, c in zip(feats, coco, strict=True):
        np.testing.assert_allclose(f.numpy(), 0.99 * c.numpy(), rtol=0.002, atol=1e-4)  # SARM starts ~x0.99
    raw = model(image)
    assert [tuple(r.shape) for r in raw] == [(1, 3, 52, 52, 6), (1, 3, 26, 26, 6), (1, 3, 13, 13, 6)]


def test_freezing_the_whole_coco_backbone_leaves_neck_and_heads_to_train() -> None:
    model = build_model("sarm-nanodet", pretrained_backbone=True)
    total = model.num_parameters()
    model.freeze_leading_blocks(6)
    assert not any(p.requires_grad for p in model.backbone.parameters())
    assert all(p.requires_grad for p in model.neck.parameters())
    assert model.num_parameters() < 0.2 * total


def test_coco_weights_fit_only_their_variant() -> None:
    from models.errors import WeightsError
    from models.net.nanodet import load_coco_nanodet

    other = build_model("sarm-tiny")
    with pytest.raises(WeightsError, match="sarm-nanodet"):
        load_coco_nanodet(other.backbone, other.neck)
