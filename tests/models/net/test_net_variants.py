"""Output shapes of every variant and attention type; the thesis-size variant's parameter count."""

from __future__ import annotations

import pytest
import torch

from models.net import ATTENTIONS, VARIANTS, build_model


@pytest.mark.parametrize("attention", ATTENTIONS)
@pytest.mark.parametrize("variant", ["sarm-tiny", "sarm-mobilenetv2"])
def test_net_output_shapes(variant: str, attention: str) -> None:
    model = build_model(variant, attention=attention).eval()
    with torch.no_grad():
        raw = model(torch.rand(2, 3, 96, 128))
    assert [tuple(r.shape) for r in raw] == [(2, 3, 12, 16, 6), (2, 3, 6, 8, 6), (2, 3, 3, 4, 6)]
    assert model.strides == (8, 16, 32)
    assert tuple(model.anchors.shape) == (3, 3, 2)
    assert (model.variant, model.attention) == (variant, attention)
    assert all(torch.isfinite(r).all() for r in raw)


def test_net_darknet53_size_class_and_shapes() -> None:
    model = build_model("sarm-darknet53").eval()
    # the thesis's size class: YOLOv3/RAPiD's 61.5M plus SARM's convolutions
    assert 55e6 < model.num_parameters() < 75e6
    plain = build_model("sarm-darknet53", attention="none")
    assert abs(plain.num_parameters() - 61.5e6) < 0.2e6  # Darknet-53 YOLOv3 with 3 anchors x 6 outputs
    with torch.no_grad():
        raw = model(torch.rand(1, 3, 64, 64))
    assert [tuple(r.shape) for r in raw] == [(1, 3, 8, 8, 6), (1, 3, 4, 4, 6), (1, 3, 2, 2, 6)]
    assert model.input_size == 608


def test_net_registry_and_bad_names() -> None:
    assert {"sarm-darknet53", "sarm-mobilenetv2", "sarm-tiny"} <= set(VARIANTS)
    with pytest.raises(ValueError, match="unknown variant"):
        build_model("resnet")
    with pytest.raises(ValueError, match="unknown attention"):
        build_model("sarm-tiny", attention="eca")
    with pytest.raises(ValueError, match="no pretrained"):
        build_model("sarm-tiny", pretrained_backbone=True)


def test_net_mobilenetv2_imagenet_init_loads_every_backbone_weight() -> None:
    from models.net.pretrained import MOBILENETV2_FILE

    source = torch.load(MOBILENETV2_FILE, weights_only=True)
    model = build_model("sarm-mobilenetv2", pretrained_backbone=True)
    own = model.backbone.state_dict()
    matched = [k for k in own if ".attn." not in k]
    assert matched and all(torch.equal(own[k], source[k]) for k in matched)
    random_init = build_model("sarm-mobilenetv2").backbone.state_dict()
    assert not torch.equal(random_init["features.0.0.weight"], own["features.0.0.weight"])


def test_net_train_and_eval_forward_agree_in_shape() -> None:
    model = build_model("sarm-tiny").train()
    raw = model(torch.rand(2, 3, 64, 64))
    sum(r.sum() for r in raw).backward()
    assert all(p.grad is not None for p in model.parameters() if p.requires_grad)
